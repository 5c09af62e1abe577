"""Physical and sensor parameters of the virtual rig, read from ``models/virtual-rig.toml``.

The file holds ``{section: {name: {value, unit, note}}}``; each note says what the parameter
means and why it has its value. :meth:`RigParameters.load` reads it (default: the file shipped
with the model catalogue, :func:`mpc_muscle.catalog.package_models_dir`);
``dataclasses.replace`` changes fields, validated again on construction;
:meth:`RigParameters.save` writes the same format back (e.g. after a calibration). Sections,
units, notes and the header comment have one home: the shipped file.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from functools import lru_cache
from pathlib import Path

from .._io import atomic_write_text
from .._validate import finite_float, positive_float
from ..catalog import package_models_dir
from ..dynamics.boucwen import bibo_class
from ..muscle import MuscleGeometry

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["RIG_FILE", "RigParameters"]

RIG_FILE = "virtual-rig.toml"


@dataclass(frozen=True)
class RigParameters:
    """Physical and sensor parameters of the virtual rig (``models/virtual-rig.toml``).

    Units as in the file: lengths [mm], masses [kg], forces [N], stiffness [N/mm], damping
    [N s/mm], pressure [MPa], compliance [mL/MPa], areas [mm^2], time constants [s], voltages [V],
    flows [L/min], pulse constants [mL/pulse]. Each field's meaning and the reason for its value
    are in the TOML file's notes; :meth:`load` reads it, ``dataclasses.replace`` changes fields.
    """

    L0: float
    b: float
    D0: float
    n_turns: float
    t_k: float
    moving_mass: float
    damping: float
    k_contract: float
    k_stretch: float
    wire_tension: float
    l_max: float
    l_min: float
    k_stop: float
    c_stop: float
    hanger_stiffness: float
    hanger_damping: float
    bw_A: float
    bw_beta: float
    bw_gamma: float
    friction_f0: float
    friction_f1: float
    compliance: float
    density: float
    cd: float
    supply_area: float
    discharge_area: float
    dp_laminar: float
    tau_proportional: float
    dead_band: float
    tau_onoff: float
    onoff_area: float
    tau_regulator: float
    pot_noise: float
    pot_resolution: float
    pressure_noise: float
    pressure_resolution: float
    fm1_pulse: float
    fm2_pulse: float
    fm_q_min: float
    fm_gate: float
    fd_tau: float
    fd_q_min: float
    fd_q_max: float
    fd_noise: float
    flex_gain: float
    flex_offset: float
    flex_noise: float
    flex_drift: float
    loadcell_noise: float
    loadcell_resolution: float
    dt_max: float
    # mechanisms added later: their defaults switch them off (the physics of older rig files)
    valve_area: float = 0.0
    pot_on_load: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, finite_float(f.name, getattr(self, f.name)))
        for name, unit in (("moving_mass", "kg"), ("compliance", "mL/MPa"), ("density", "kg/m^3"),
                           ("supply_area", "mm^2"), ("discharge_area", "mm^2"),
                           ("onoff_area", "mm^2"), ("dp_laminar", "MPa"),
                           ("tau_proportional", "s"), ("tau_onoff", "s"), ("tau_regulator", "s"),
                           ("k_stretch", "N/mm"), ("k_stop", "N/mm"),
                           ("hanger_stiffness", "N/mm"), ("dt_max", "s")):
            positive_float(name, getattr(self, name), unit)
        for name, unit in (("damping", "N s/mm"), ("k_contract", "N/mm"), ("c_stop", "N s/mm"),
                           ("valve_area", "mm^2"),
                           ("hanger_damping", "N s/mm"), ("wire_tension", "N"),
                           ("friction_f0", "N"), ("friction_f1", "N/MPa")):
            finite_float(name, getattr(self, name), unit, lo=0.0)
        finite_float("cd", self.cd, "-", lo=0.0, hi=1.0, lo_open=True)
        finite_float("dead_band", self.dead_band, "V", lo=0.0, hi=10.0, hi_open=True)
        if self.pot_on_load not in (0.0, 1.0):
            raise ValueError(f"pot_on_load must be 0 (the potentiometer's wire on the muscle's "
                             f"end fitting) or 1 (on the hanging load) [-], got "
                             f"{self.pot_on_load!r}")
        finite_float("l_min", self.l_min, "mm", hi=0.0)
        geo = self.geometry  # validates L0, b, n, t_k
        finite_float("l_max", self.l_max, "mm", lo=0.0, lo_open=True,
                     hi=geo.L0 - geo.b / math.sqrt(3.0), hi_open=True)
        finite_float("l_min", self.l_min, "mm", lo=geo.L0 - geo.b, lo_open=True, hi=0.0)
        if self.bw_A <= 0 or bibo_class(self.bw_A, self.bw_beta, self.bw_gamma) != "I":
            raise ValueError(f"Bouc-Wen friction parameters must be class I (Table 4.1: A > 0, "
                             f"beta + gamma > 0, beta - gamma >= 0) [1/mm], got "
                             f"A={self.bw_A:g}, beta={self.bw_beta:g}, gamma={self.bw_gamma:g}")

    @property
    def geometry(self) -> MuscleGeometry:
        """The muscle braid geometry (Table 6.2 by default)."""
        return MuscleGeometry(L0=self.L0, b=self.b, D0=self.D0, n=self.n_turns, t_k=self.t_k)

    def blocking_load(self, supply_pressure: float) -> float:
        """Return the largest load the muscle lifts at ``supply_pressure`` [MPa], in kg.

        The muscle's blocking force at the natural length ``L0`` (Eq. 4.11, ``F = -p dV/dL``,
        :func:`mpc_muscle.muscle.thick_wall_force`) less the potentiometer wire's tension,
        over ``g``: a heavier load hangs below the rest length whatever the valves do.
        """
        from ..muscle import G, thick_wall_force

        p = finite_float("supply_pressure", supply_pressure, "MPa", lo=0.0)
        return max(0.0, (float(thick_wall_force(self.L0, p, self.geometry))
                         - self.wire_tension) / G)

    @classmethod
    def load(cls, path: str | Path | None = None) -> RigParameters:
        """Read ``{section: {name: {value, unit, note}}}`` from ``path``.

        Default: the shipped ``models/virtual-rig.toml``, found like the model catalogue.
        """
        if path is None:
            return _default_parameters()
        return _read_parameters(Path(path))

    def save(self, path: str | os.PathLike[str], notes: Mapping[str, str] | None = None) -> Path:
        """Write the parameters to ``path`` in the format :meth:`load` reads; return the path.

        The sections, units, notes, order and header comment are those of the shipped
        ``models/virtual-rig.toml``; values are written with ``repr`` so that
        ``RigParameters.load(p.save(path)) == p`` exactly. The file is written atomically
        (:func:`mpc_muscle._io.atomic_write_text`).

        Parameters
        ----------
        path : str or os.PathLike
            Target TOML file (folders are created).
        notes : Mapping[str, str], optional
            New notes of chosen fields, e.g. ``{"k_contract": "calibrated: 0.55 +- 0.01"}``;
            the other fields keep the shipped notes.

        Returns
        -------
        Path
            ``path``.

        Raises
        ------
        ValueError
            ``notes`` names a field that does not exist or is not a string.
        """
        notes = dict(notes or {})
        names = {f.name for f in fields(self)}
        unknown = sorted(set(notes) - names)
        if unknown:
            raise ValueError(f"notes: unknown rig parameters {unknown}")
        for name, note in notes.items():
            if not isinstance(note, str):
                raise ValueError(f"notes[{name!r}] must be a str, got {note!r}")
        header, layout = _layout()
        lines = [header]
        for section, entries in layout:
            lines.append(f"\n[{section}]")
            for name, unit, note in entries:
                lines.append(f"{name} = {{ value = {float(getattr(self, name))!r}, "
                             f"unit = {_toml_string(unit)}, "
                             f"note = {_toml_string(notes.get(name, note))} }}")
        return atomic_write_text(path, "\n".join(lines) + "\n")


def _read_parameters(path: Path) -> RigParameters:
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    values: dict[str, float] = {}
    for section, table in doc.items():
        if not isinstance(table, dict):
            raise ValueError(f"{path}: top-level key {section!r} must be a table")
        for name, rec in table.items():
            if not isinstance(rec, dict) or "value" not in rec or "unit" not in rec:
                raise ValueError(f"{path}: [{section}] {name} must be {{ value, unit, note }}")
            values[name] = rec["value"]
    names = {f.name for f in fields(RigParameters)}
    unknown = sorted(set(values) - names)
    # a field with a default is a mechanism added later; an older file without it keeps the
    # older physics
    missing = sorted(f.name for f in fields(RigParameters)
                     if f.name not in values and f.default is MISSING)
    if unknown or missing:
        raise ValueError(f"{path}: unknown rig parameters {unknown}, missing {missing}")
    return RigParameters(**values)


def _shipped_file() -> Path:
    folder = package_models_dir()
    if folder is None or not (folder / RIG_FILE).is_file():
        raise FileNotFoundError(f"{RIG_FILE} not found in the model catalogue folder {folder}")
    return folder / RIG_FILE


@lru_cache(maxsize=1)
def _default_parameters() -> RigParameters:
    return _read_parameters(_shipped_file())


@lru_cache(maxsize=None)
def unit_of(name: str) -> str:
    """Return the unit of the ``RigParameters`` field ``name`` (the shipped file's), else "-"."""
    for _, entries in _layout()[1]:
        for field_name, unit, _ in entries:
            if field_name == name:
                return unit
    return "-"


@lru_cache(maxsize=1)
def _layout() -> tuple[str, list[tuple[str, list[tuple[str, str, str]]]]]:
    """Header comment and ``[(section, [(name, unit, note)])]`` of the shipped file."""
    path = _shipped_file()
    text = path.read_text(encoding="utf-8")
    header = []
    for line in text.splitlines():
        if line.startswith("["):
            break
        header.append(line)
    doc = tomllib.loads(text)
    layout = [(section, [(name, str(rec["unit"]), str(rec.get("note", "")))
                         for name, rec in table.items()]) for section, table in doc.items()]
    listed = {name for _, entries in layout for name, _, _ in entries}
    missing = sorted({f.name for f in fields(RigParameters)} - listed)
    if missing:
        raise ValueError(f"{path}: missing rig parameters {missing}")
    return "\n".join(header).rstrip(), layout


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string (JSON's escapes are TOML's; DEL must be escaped too)."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")
