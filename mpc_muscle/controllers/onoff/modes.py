"""Mode order of the On/Off valve pair (Table 5.5) as the search indexes it, and Keep models.

A mode sequence ``m(k) .. m(k+P-1)`` is a list of indices into :data:`MODE_ORDER`; its code is
the base-3 number with the first step most significant (:mod:`.search`), so that the
lexicographic order of sequences is the order of their codes.
"""

from __future__ import annotations

from ...valve_mode import ValveMode

__all__ = ["I_DISCHARGE", "I_KEEP", "I_SUPPLY", "KEEP_MODELS", "MODE_ORDER"]

#: Fixed mode order used to index sequences and to break ties (lexicographic, Keep first).
MODE_ORDER: tuple[ValveMode, ValveMode, ValveMode] = (ValveMode.KEEP, ValveMode.SUPPLY,
                                                      ValveMode.DISCHARGE)
#: Indices of Keep, Supply and Discharge in :data:`MODE_ORDER`.
I_KEEP, I_SUPPLY, I_DISCHARGE = 0, 1, 2
#: Predictions of Keep: ``"hold"`` ``l(k+1) = l(k)`` (both valves closed, water incompressible),
#: ``"zero-input"`` the model with u = 0 V.
KEEP_MODELS = ("hold", "zero-input")
