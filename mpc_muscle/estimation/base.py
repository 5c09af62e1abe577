"""What every displacement estimator shares: ``EstimateInfo``, the protocol, offline replay.

The estimators (:mod:`~mpc_muscle.estimation.flow` method II,
:mod:`~mpc_muscle.estimation.modified_flow` modified method II,
:mod:`~mpc_muscle.estimation.flex` method I; thesis chapter 6) have ``reset()`` and
``update(measurement) -> displacement [mm]``; the returned value is always finite, and ``info``
(:class:`EstimateInfo`) says when the input was bad or the result was clipped. They read only
the sensor readings of a :class:`~mpc_muscle.rig.measurement.Measurement`, never the true state,
so they can close a loop in place of the potentiometer
(``mpc_muscle.simulate(..., estimator=...)``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["DisplacementEstimator", "EstimateInfo", "estimate_series"]


@dataclass(frozen=True)
class EstimateInfo:
    """Diagnostics of one estimator update.

    Attributes
    ----------
    status : str
        ``"ok"``; ``"bad_input"`` (a needed reading was NaN or infinite: the last estimate is
        held); ``"clipped_low"`` / ``"clipped_high"`` (the volume or diameter lay outside the
        monotone branch and the length was clipped to ``b`` / ``b / sqrt(3)``);
        ``"extrapolated"`` (modified method II outside the calibrated volume range; method II
        with a pressure outside the range its compliance was calibrated over).
    clipped : bool
        True when the estimate was clipped to the branch.
    net_volume : float
        Net volume since reset used for the estimate [mL] (NaN for the flex sensor).
    length : float
        Estimated muscle length L [mm].
    diameter : float
        Estimated diameter D [mm] (method I; NaN otherwise).
    """

    status: str = "ok"
    clipped: bool = False
    net_volume: float = math.nan
    length: float = math.nan
    diameter: float = math.nan


class DisplacementEstimator(Protocol):
    """An estimator a closed loop can run on: ``reset()``, ``update(measurement) -> l [mm]``."""

    info: EstimateInfo

    def reset(self) -> None:
        """Forget all history (the muscle is assumed at rest at its initial displacement)."""

    def update(self, measurement: Any) -> float:
        """Displacement estimate l [mm] from one measurement (always finite)."""


def estimate_series(estimator: DisplacementEstimator, measurements: Sequence[Any]
                    ) -> NDArray[np.float64]:
    """Reset ``estimator`` and feed it ``measurements``; returns the estimates, shape (N,) [mm].

    The estimators are causal, so this equals running them online in the same loop.
    """
    estimator.reset()
    return np.array([estimator.update(m) for m in measurements], dtype=float)

