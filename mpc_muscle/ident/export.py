"""Write identified models in the catalogue's TOML schema (SPEC section 2)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .._io import atomic_write_text
from ..dynamics.arx import ARX


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))  # a TOML basic string is JSON-compatible for our content


def model_to_toml(model: ARX, *, name: str, source: str, input_name: str = "u",
                  output_name: str = "l", load_kg: float = 0.0, notes: str = "",
                  provenance: str | None = None) -> str:
    """Catalogue entry text for an identified ARX model (loadable with ``catalog.load_file``).

    The entry states its operating point (``[model.operating_point]``) with ``provenance``
    (default: the data means when the model has an operating point, else "not detrended").
    """
    lines = [
        "[[model]]",
        f"name = {_toml_value(name)}",
        f"source = {_toml_value(source)}",
        f"Ts = {_toml_value(float(model.Ts))}",
        f"input = {{ name = {_toml_value(input_name)}, unit = {_toml_value(model.input_unit)} }}",
        f"output = {{ name = {_toml_value(output_name)}, "
        f"unit = {_toml_value(model.output_unit)} }}",
        f"theta = {_toml_value([float(x) for x in model.theta])}",
        f"na = {model.na}",
        f"nb = {model.nb}",
        f"nk = {model.nk}",
        f"load_kg = {_toml_value(float(load_kg))}",
        f"stable = {_toml_value(model.is_stable)}",
    ]
    if model.is_stable:
        lines.append(f"dc_gain = {_toml_value(float(model.dc_gain))}")
    if notes:
        lines.append(f"notes = {_toml_value(notes)}")
    if provenance is None:
        provenance = ("means of the identification data (fitted about the mean)"
                      if model.y_op or model.u_op else
                      "identification data not detrended: y_op = u_op = 0")
    # a sub-table: must come after the entry's own keys
    lines.append("[model.operating_point]")
    lines.append(f"y_op = {_toml_value(float(model.y_op))}")
    lines.append(f"u_op = {_toml_value(float(model.u_op))}")
    lines.append(f"provenance = {_toml_value(provenance)}")
    return "\n".join(lines) + "\n"


def write_model_toml(path: str | os.PathLike[str], model: ARX, **kwargs: object) -> Path:
    """Write :func:`model_to_toml` atomically to ``path``."""
    return atomic_write_text(path, model_to_toml(model, **kwargs))  # type: ignore[arg-type]
