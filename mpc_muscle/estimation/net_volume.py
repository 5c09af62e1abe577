"""Net volume from one-way flowmeters, Eq. 6.1: ``dV = integral (q_in - q_out) dt`` [mL].

The input of method II (:mod:`~mpc_muscle.estimation.flow`) and of modified method II
(:mod:`~mpc_muscle.estimation.modified_flow`).

What a flowmeter reading means (the rig's sensors, SPEC section 7), and what is done about it:

* **pulse** (FM1 NDV10-STD1, 1.12 mL/pulse in; FM2, 2.78 mL/pulse out; Fig. 6.12):
  ``volume_in`` / ``volume_out`` are whole pulses times the pulse constant, counted since reset.
  The counters are cumulative, so the quantisation does not accumulate: the net volume is wrong by
  less than one pulse of each meter (-2.78 .. +1.12 mL, about -2.8 .. +1.1 mm at L0). Flow below
  the minimum (0.5 L/min) does not turn the impeller and is lost for good: it accumulates.
  The flow readings ``flow_in`` / ``flow_out`` are gate averages of the counts (late by half a
  gate); they are integrated only when the counters are absent (NaN).
* **lag** (two FD-M10AY, Table 6.1): the reading is the flow through a first-order lag of the
  datasheet response time ``tau`` (0.5 s), shown as 0 below 0.5 L/min. For a first-order lag
  ``integral q dt = integral y dt + tau y``, so the volume is the integrated reading plus
  ``tau`` times the reading (lag compensation, on by default). While the reading is cut to 0 the
  hidden lag output is modelled as decaying with ``tau`` (the flow assumed stopped): this counts
  the tail of ``tau * q_min`` (4.2 mL) that the cut-off hides after every flow pulse, which would
  otherwise accumulate. A true flow that stays below the minimum is invisible and accumulates.
* both kinds measure one direction only. Method II of the thesis had only the inlet meter
  (``use_outlet=False``): then only the contraction phase is observable; every outflow is missed
  and the estimate can only grow. Nothing in the readings shows the missed outflow, so this is
  documented here, not flagged.

Units (SPEC section 1): volume [mL], flow [L/min], pulse constants [mL/pulse], time [s].
"""

from __future__ import annotations

import math
from typing import Any

from .._validate import finite_float, one_of

__all__ = ["METERS", "NetVolume"]

METERS = ("pulse", "lag")
_ML_PER_LMIN_S = 1000.0 / 60.0  # 1 L/min for 1 s = 16.67 mL


class NetVolume:
    """Eq. 6.1, ``dV = integral (q_in - q_out) dt``, from the flowmeter readings only [mL].

    See the module docstring for what the readings of each meter type mean.

    Parameters
    ----------
    meter : {"pulse", "lag"}
        ``"pulse"``: counting meters (``VirtualRig(flowmeters="fig6.12")``): the cumulative
        counters ``volume_in`` / ``volume_out`` are used (the flow readings are integrated only if
        the counters are NaN). ``"lag"``: analog meters with a first-order response
        (``flowmeters="fd-m10ay"``): the flow readings are integrated (rectangle rule over the
        measured time step) and, with ``lag_compensation``, corrected by ``tau`` times the
        modelled lag output.
    tau : float
        Response time constant of the lag meters [s], ``> 0`` (Table 6.1: 0.5 s).
    lag_compensation : bool
        Invert the first-order lag (``meter="lag"`` only).
    use_outlet : bool
        Subtract the outlet meter (modified method II, Fig. 6.12). ``False`` is the thesis's
        method II with one inlet meter: only the contraction phase is observable.
    pulse_ml : (float, float), optional
        Pulse constants of the inlet and outlet meters [mL/pulse] (``meter="pulse"``; FM1
        1.12, Table 6.3; FM2 2.78, assumed). When given, half a pulse is added to each counter
        once it has counted: the uncounted remainder lies in ``[0, pulse)``, so the midpoint
        halves the worst quantisation error and removes its bias.
    """

    def __init__(self, meter: str = "pulse", *, tau: float = 0.5, lag_compensation: bool = True,
                 use_outlet: bool = True, pulse_ml: tuple[float, float] | None = None) -> None:
        one_of("meter", meter, METERS)
        self.meter = meter
        self.tau = finite_float("tau", tau, "s", lo=0.0, lo_open=True)
        self.lag_compensation = bool(lag_compensation)
        self.use_outlet = bool(use_outlet)
        if pulse_ml is not None:
            pulse_ml = (finite_float("pulse_ml[0]", pulse_ml[0], "mL/pulse", lo=0.0),
                        finite_float("pulse_ml[1]", pulse_ml[1], "mL/pulse", lo=0.0))
        self.pulse_ml = pulse_ml
        self.reset()

    def reset(self) -> None:
        """Zero volume; the next update's time is the start of the integral."""
        self._t: float | None = None
        self._int = [0.0, 0.0]  # integrated (modelled) lag output, in / out [mL]
        self._y = [0.0, 0.0]  # modelled lag output [L/min]
        self._from_flow = [0.0, 0.0]  # pulse meters without counters: integrated readings
        self.value = 0.0
        self.ok = True

    def _lag(self, i: int, r: float, dt: float) -> float:
        """Volume through meter ``i`` [mL] from its lagged reading ``r`` [L/min]."""
        if r > 0.0:
            y = r
        else:  # cut off below q_min: the hidden lag output decays with tau (flow assumed 0)
            y = self._y[i] * math.exp(-dt / self.tau) if self.lag_compensation else 0.0
        # rectangle rule with the new value, as a DAQ integrating the reading would
        self._int[i] += y * dt * _ML_PER_LMIN_S
        self._y[i] = y
        comp = self.tau * y * _ML_PER_LMIN_S if self.lag_compensation else 0.0
        return self._int[i] + comp

    def update(self, m: Any) -> float:
        """Net volume since reset [mL] after measurement ``m``; holds the last value on bad input.

        ``self.ok`` is False when a needed reading was not finite.
        """
        t = float(getattr(m, "t", math.nan))
        dt = 0.0 if self._t is None or not math.isfinite(t) else max(t - self._t, 0.0)
        if math.isfinite(t):
            self._t = t
        n = 2 if self.use_outlet else 1
        vols = [0.0, 0.0]
        ok = True
        for i, (vname, qname) in enumerate((("volume_in", "flow_in"),
                                            ("volume_out", "flow_out"))[:n]):
            v = float(getattr(m, vname, math.nan))
            q = float(getattr(m, qname, math.nan))
            if self.meter == "pulse":
                if math.isfinite(v):
                    vols[i] = v
                    if self.pulse_ml is not None and v > 0.0:
                        vols[i] += 0.5 * self.pulse_ml[i]
                elif math.isfinite(q):
                    self._from_flow[i] += max(q, 0.0) * dt * _ML_PER_LMIN_S
                    vols[i] = self._from_flow[i]
                else:
                    ok = False
            else:
                if math.isfinite(q):
                    vols[i] = self._lag(i, max(q, 0.0), dt)
                else:
                    ok = False
        self.ok = ok
        if ok:
            self.value = vols[0] - vols[1]
        return self.value
