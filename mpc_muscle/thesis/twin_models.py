"""The thesis's models identified on the twin with the thesis's protocol (SPEC section 13).

``twin-g2`` (Ts 0.01 s, ARX(2,2,1) as Eq. 5.1: the one-point MPC's model; the printed G2 is
unstable), ``twin-g3`` (Ts 0.1 s, ARX(2,1,1) as Eq. 5.49), ``twin-g3-bw`` (twin-g3 with Bouc-Wen
hysteresis in its lag-1 term, the proportional-valve hybrid), ``twin-g4`` (On/Off valves,
ARX(1,1,1) as Eq. 5.55) and ``twin-g4-bw`` (twin-g4 with Bouc-Wen, Eq. 5.56 / Table 5.3).

Protocol (section 4.4): the valve input is a maximum-length PRBS (:func:`mpc_muscle.prbs`)
with a 12 s bit (4.4.1: "it is 12 s"), levels +-10 V (the valve's full range; the thesis gives
no amplitude: assumption), :data:`BITS` bits, seed 1, no load, from rest; the data sampled at
the model's Ts; least squares on detrended data (means removed, MATLAB's ``detrend``; the
model keeps them as its operating point). The Bouc-Wen parts (n = 1, class I) are fitted by
output error (:func:`mpc_muscle.ident.fit_hysteresis_arx`) on the same record with the ARX part
held. G1 (pressure -> displacement, Eq. 4.17) is fitted on the twin-g3 record's measured
pressure: the thesis drove the valve with the PRBS and took the supply pressure it produced
as G1's input (4.4.2, Fig. 4.6).

Regenerate ``models/twin.toml`` after the rig changes with ``python -m
mpc_muscle.thesis.twin_models`` (or ``mpc-muscle thesis --regenerate-models``). The file is
reproducible: numbers rounded to :data:`DIGITS` significant digits, the rig's parameter digest
recorded, no date. On the shipped rig, :func:`twin` reads the file when its digest matches
(else it identifies afresh: the same numbers, slower).
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._io import atomic_write_text
from .._validate import one_of
from ..catalog import package_models_dir
from ..dynamics import ARX, BoucWen, HysteresisARX
from ..ident import fit_arx, fit_hysteresis_arx, prbs
from ..ident.export import model_to_toml
from .context import SEED, Context
from .rig_runs import open_loop, quiet_solver

__all__ = ["BIT", "BITS", "DIGITS", "FILE", "NAMES", "SPECS", "fit_on", "g1", "record",
           "regenerate", "twin", "twin_toml"]

Array = NDArray[np.float64]

#: PRBS bit [s] (section 4.4.1)
BIT = 12.0
#: PRBS bits per record
BITS = 40
#: significant digits written to the catalogue (and used by a fresh identification)
DIGITS = 10
#: the catalogue file
FILE = "twin.toml"
#: name -> (Ts [s], valves, (na, nb, nk), hybrid, thesis source)
SPECS: dict[str, tuple[float, str, tuple[int, int, int], bool, str]] = {
    "twin-g2": (0.01, "proportional", (2, 2, 1), False, "Eq. 5.1 protocol on the twin"),
    "twin-g3": (0.1, "proportional", (2, 1, 1), False, "Eq. 5.49 protocol on the twin"),
    "twin-g3-bw": (0.1, "proportional", (2, 1, 1), True,
                   "Eq. 5.49 + Bouc-Wen (Eq. 4.25 form) on the twin"),
    "twin-g4": (0.1, "onoff", (1, 1, 1), False, "Eq. 5.55 protocol on the twin"),
    "twin-g4-bw": (0.1, "onoff", (1, 1, 1), True, "Eq. 5.56 / Table 5.3 protocol on the twin"),
}
NAMES = tuple(SPECS)


def _r(x: float) -> float:
    return float(f"{float(x):.{DIGITS}g}")


def record(ctx: Context, Ts: float, valves: str, seed: int | None = None,
           bits: int = BITS, bit: float = BIT, amplitude: float = 10.0) -> dict[str, Array]:
    """Return the identification record: PRBS ``u`` [V], measured ``l`` [mm], ``p`` [MPa].

    ``bits`` bits of ``bit`` s (default :data:`BIT`) at ``Ts``, levels +-``amplitude`` V
    (default 10), from rest, no load; ``seed`` (default the context's) seeds the PRBS and the
    sensor noise.
    """
    sd = ctx.seed if seed is None else int(seed)

    def run() -> dict[str, Array]:
        bp = max(1, round(bit / Ts))
        u = prbs(bits * bp, bit_period=bp, levels=(-amplitude, amplitude), seed=sd)
        y, p = open_loop(ctx.rig(Ts=Ts, valves=valves, seed=sd), u)
        return {"u": u, "l": y, "p": p}
    return ctx.memo(("prbs", Ts, valves, sd, bits, float(bit), float(amplitude)), run)


#: margin on the record's largest one-sample change for the hybrid's w update (a closed loop
#: moves no faster than the PRBS's full-opening strokes; noise and the load's sway add a little)
INCREMENT_MARGIN = 1.5


def max_increment(l: Array) -> float:
    """Return the one-sample change [mm] the hybrid's w update must stay bounded for.

    ``INCREMENT_MARGIN`` times the record's largest ``|l(k+1) - l(k)|``
    (:func:`mpc_muscle.ident.fit_hysteresis_arx`'s ``max_increment``): the forward difference
    of Eq. 4.24 then keeps w within its bound for every step the muscle makes.
    """
    return INCREMENT_MARGIN * float(np.max(np.abs(np.diff(np.asarray(l, dtype=float)))))


def _rounded_arx(model: ARX, name: str) -> ARX:
    return ARX.from_theta([_r(v) for v in model.theta], model.na, model.nb, model.nk,
                          model.Ts, y_op=_r(model.y_op), u_op=_r(model.u_op),
                          name=name.replace("-", "_"), input_unit=model.input_unit,
                          output_unit=model.output_unit)


def _fit(ctx: Context, name: str) -> ARX | HysteresisARX:
    Ts, valves, (na, nb, nk), hybrid, _ = SPECS[name]
    d = record(ctx, Ts, valves)
    if hybrid:
        base = _fit_or_load(ctx, name.removesuffix("-bw"))
        if not isinstance(base, ARX):  # pragma: no cover - SPECS pairs each hybrid with an ARX
            raise TypeError(f"{name}: the linear part must be an ARX model")
        with warnings.catch_warnings(), quiet_solver():
            warnings.simplefilter("ignore")
            fit = fit_hysteresis_arx(d["u"], d["l"], base, y0=float(d["l"][0]),
                                     max_increment=max_increment(d["l"]))
        q = {k: _r(v) for k, v in fit.params.items()}
        bw = BoucWen(A=q["A"], beta=q["beta"], gamma=q["gamma"], n=1.0, Ts=Ts,
                     allow_class_v=True)
        return HysteresisARX(base, bw, alpha=q["alpha"], name=name.replace("-", "_"))
    arx = fit_arx(d["u"], d["l"], na, nb, nk, Ts, remove_mean=True, name=name).model
    return _rounded_arx(arx, name)


def _from_catalogue(ctx: Context, name: str) -> ARX | HysteresisARX | None:
    """Return the shipped entry if it was identified on this context's rig and seed, else None."""
    from .. import catalog

    if ctx.seed != SEED or not ctx.default_rig:
        return None
    try:
        e = catalog.entry(name)
    except ValueError:
        return None
    prov = e.data.get("provenance", {})
    if not isinstance(prov, dict) or prov.get("rig_digest") != ctx.digest:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return catalog.load(name)


def _fit_or_load(ctx: Context, name: str) -> ARX | HysteresisARX:
    def make() -> ARX | HysteresisARX:
        m = _from_catalogue(ctx, name)
        return _fit(ctx, name) if m is None else m
    return ctx.memo(("twin", name), make)


def twin(ctx: Context, name: str) -> Any:
    """Model ``name`` (:data:`NAMES`) identified on the context's rig (cached in the context).

    On the shipped rig with the default seed, the catalogue entry (``models/twin.toml``) when
    it records this rig's digest; otherwise a fresh identification (module docstring).
    """
    one_of("name", name, NAMES)
    return _fit_or_load(ctx, name)


def g1(ctx: Context, bit: float = BIT, amplitude: float = 10.0) -> ARX:
    """G1 (pressure [MPa] -> l [mm], ARX(1,1,1), Eq. 4.17) on the twin-g3 record (detrended).

    ``bit`` [s] and ``amplitude`` [V] change the record's PRBS (the protocol's: 12 s, 10 V).
    """
    def make() -> ARX:
        d = record(ctx, 0.1, "proportional", bit=bit, amplitude=amplitude)
        m = fit_arx(d["p"], d["l"], 1, 1, 1, 0.1, remove_mean=True, input_unit="MPa",
                    name="twin G1").model
        return _rounded_arx(m, "twin-g1")
    return ctx.memo(("g1", float(bit), float(amplitude)), make)


def fit_on(ctx: Context, name: str, bit: float) -> ARX:
    """Linear twin model ``name`` identified with another PRBS bit [s] (a probe; not cached)."""
    Ts, valves, (na, nb, nk), hybrid, _ = SPECS[name]
    if hybrid:
        raise ValueError(f"name must be a linear twin model, got {name!r}")
    d = record(ctx, Ts, valves, bit=bit)
    return fit_arx(d["u"], d["l"], na, nb, nk, Ts, remove_mean=True, name=name).model


def _entry(ctx: Context, name: str) -> str:
    Ts, valves, orders, hybrid, source = SPECS[name]
    m = twin(ctx, name)
    arx = m.arx if isinstance(m, HysteresisARX) else m
    bit = round(BIT / Ts)
    valve_text = "On/Off valves (+10 V Supply, -10 V Discharge)" if valves == "onoff" else \
        "proportional valves"
    protocol = (f"{valve_text}, PRBS +-10 V, bit {BIT:g} s ({bit} samples), {BITS} bits, "
                f"seed {ctx.seed}, Ts {Ts:g} s, no load, from rest; ARX{orders} least squares "
                "on detrended data" + ("; Bouc-Wen (n = 1, class I) by output error on the "
                                       "same record, ARX part held, its w update bounded for "
                                       f"one-sample changes up to {INCREMENT_MARGIN:g} x the "
                                       "record's largest" if hybrid else ""))
    text = model_to_toml(arx, name=name, source=source, load_kg=0.0,
                         notes=f"identified on the virtual rig: {protocol}",
                         provenance="means of the identification record (detrended fit)")
    text = text.replace('input = { name = "u", unit = "V" }',
                        'input = { name = "u", unit = "V", description = "'
                        + ("On/Off valve command (+10 supply, -10 discharge)" if valves ==
                           "onoff" else "valve command voltage") + '" }')
    lines = [text.rstrip("\n"), "[model.provenance]", f'rig_digest = "{ctx.digest}"',
             f'protocol = "{protocol}"', f"seed = {ctx.seed}"]
    if isinstance(m, HysteresisARX):
        bw = m.boucwen
        lines += ["[model.hysteresis]", f"A = {bw.A_bw!r}", f"alpha = {m.alpha!r}",
                  f"beta = {bw.beta!r}", f"gamma = {bw.gamma!r}", "n = 1.0",
                  f'class = "{bw.bibo_class}"']
    return "\n".join(lines) + "\n"


def twin_toml(ctx: Context | None = None) -> str:
    """Return the text of ``models/twin.toml`` for the context's rig (default: the shipped rig).

    Always a fresh identification (the catalogue is what it writes, not what it reads).
    """
    ctx = Context(quick=False) if ctx is None else ctx
    fresh = Context(ctx.params, quick=ctx.quick, seed=ctx.seed)
    for name in NAMES:  # identify without reading the shipped file
        fresh.cache[("twin", name)] = _fit(fresh, name)
    head = ("# The thesis's models identified on the virtual rig with the thesis's protocol\n"
            "# (mpc_muscle.thesis.twin_models). Generated: do not edit; regenerate with\n"
            "#     python -m mpc_muscle.thesis.twin_models\n")
    return head + "\n" + "\n".join(_entry(fresh, n) for n in NAMES)


def default_path() -> Path:
    """``models/twin.toml`` of the source tree (or of the installed package)."""
    folder = package_models_dir()
    if folder is None:
        raise FileNotFoundError("no models/ folder found for twin.toml")
    return folder / FILE


def regenerate(path: str | Path | None = None) -> Path:
    """Identify the twin models on the shipped rig and write ``path`` (default models/twin.toml)."""
    p = default_path() if path is None else Path(path)
    return atomic_write_text(p, twin_toml())


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mpc_muscle.thesis.twin_models [PATH]``: regenerate the twin entries."""
    args = list(sys.argv[1:] if argv is None else argv)
    p = regenerate(args[0] if args else None)
    print(f"wrote {p}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
