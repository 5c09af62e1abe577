"""Exception hierarchy of mpc_muscle.

Errors caused by bad input subclass :class:`ValueError` so that callers can catch the
standard exception; the message always names the offending parameter, its unit and the
allowed range.
"""

from __future__ import annotations


class MpcMuscleError(Exception):
    """Base class of every error raised by mpc_muscle."""


class ModelError(MpcMuscleError, ValueError):
    """A model definition is invalid (bad coefficients, unstable where stability is required)."""


class CatalogError(ModelError):
    """A catalogue entry is unknown or fails validation."""


class IdentificationError(MpcMuscleError, ValueError):
    """Identification data are unusable (too short, not exciting, non-finite)."""


class SolverError(MpcMuscleError, RuntimeError):
    """A numerical solver failed in a way that cannot be recovered from."""


class CompileError(SolverError):
    """The C compiler refused generated code (the message holds the command and its output).

    A :class:`SolverError` (an exported controller that cannot be built cannot run).
    """


class MpcMuscleWarning(UserWarning):
    """Base class of mpc_muscle warnings."""


class UnstableModelWarning(MpcMuscleWarning):
    """A model with poles outside the unit circle was loaded."""


class HysteresisClassWarning(MpcMuscleWarning):
    """Bouc-Wen parameters in classes II-IV (not thermodynamically admissible)."""


class ReachWarning(MpcMuscleWarning):
    """A reference outside the steady reach of a controller's model.

    The reach follows from the model's operating point, DC gain and the input bounds; the
    model cannot predict reaching such a reference.
    """


class CatalogWarning(MpcMuscleWarning):
    """A catalogue file on the search path was skipped (malformed, or a duplicate name)."""


class CalibrationWarning(MpcMuscleWarning):
    """A rig calibration's residuals do not look like the sensor noise (misspecification).

    Autocorrelated residuals or a fit far from the noise floor: the model does not describe the
    log (a changed parameter not calibrated, a local optimum), and the intervals describe the
    best fit of this model rather than the true values.
    """
