"""Write identified models in the catalogue's TOML schema (SPEC section 2)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .._io import atomic_write_text
from ..dynamics.arx import ARX

__all__ = ["model_to_toml", "toml_value", "write_model_toml"]


def _plain(v: Any) -> Any:
    """``v`` with numpy scalars and arrays as the Python values tomli-w writes."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def toml_value(v: Any) -> str:
    """``v`` as a TOML value on one line, written by tomli-w.

    Numpy scalars become the Python value (``np.int64(2)`` -> ``2``, ``np.bool_(True)`` ->
    ``true``, ``np.float32(0.5)`` -> ``0.5``), numpy arrays and sequences one-line arrays;
    strings are escaped as TOML basic strings. ``TypeError`` for a value TOML cannot hold.
    """
    v = _plain(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    line: str = tomli_w.dumps({"v": v})       # str whether or not tomli-w's types are seen
    return line.removeprefix("v = ").rstrip("\n")


def model_to_toml(model: ARX, *, name: str, source: str, input_name: str = "u",
                  output_name: str = "l", load_kg: float = 0.0, notes: str = "",
                  provenance: str | None = None) -> str:
    """Catalogue entry text for an identified ARX model (loadable with ``catalog.load_file``).

    The entry states its operating point (``[model.operating_point]``) with ``provenance``
    (default: the data means when the model has an operating point, else "not detrended").
    """
    lines = [
        "[[model]]",
        f"name = {toml_value(name)}",
        f"source = {toml_value(source)}",
        f"Ts = {toml_value(float(model.Ts))}",
        f"input = {{ name = {toml_value(input_name)}, unit = {toml_value(model.input_unit)} }}",
        f"output = {{ name = {toml_value(output_name)}, "
        f"unit = {toml_value(model.output_unit)} }}",
        f"theta = {toml_value([float(x) for x in model.theta])}",
        f"na = {model.na}",
        f"nb = {model.nb}",
        f"nk = {model.nk}",
        f"load_kg = {toml_value(float(load_kg))}",
        f"stable = {toml_value(model.is_stable)}",
    ]
    if model.is_stable:
        lines.append(f"dc_gain = {toml_value(float(model.dc_gain))}")
    if notes:
        lines.append(f"notes = {toml_value(notes)}")
    if provenance is None:
        provenance = ("means of the identification data (fitted about the mean)"
                      if model.y_op or model.u_op else
                      "identification data not detrended: y_op = u_op = 0")
    # a sub-table: must come after the entry's own keys
    lines.append("[model.operating_point]")
    lines.append(f"y_op = {toml_value(float(model.y_op))}")
    lines.append(f"u_op = {toml_value(float(model.u_op))}")
    lines.append(f"provenance = {toml_value(provenance)}")
    return "\n".join(lines) + "\n"


def write_model_toml(path: str | os.PathLike[str], model: ARX, **kwargs: object) -> Path:
    """Write :func:`model_to_toml` atomically to ``path``."""
    return atomic_write_text(path, model_to_toml(model, **kwargs))  # type: ignore[arg-type]
