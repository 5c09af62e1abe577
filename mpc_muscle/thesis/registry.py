"""The scorecard's rows, by id, in the thesis's order (chapters 3-6).

The row modules register their rows on import; :func:`rows` imports them on first use.
"""

from __future__ import annotations

import importlib

from .card import Row

__all__ = ["MODULES", "register", "row", "rows"]

#: the row modules, in the order of the thesis
MODULES = ("rows_ch3_4", "rows_ch5_pi", "rows_ch5_mpc", "rows_ch6")
_ROWS: dict[str, Row] = {}
_MODULE: dict[str, str] = {}
_loaded: list[bool] = []


def register(module: str, *new: Row) -> None:
    """Add the rows of row module ``module`` (its ``__name__``); an id may be registered once."""
    for r in new:
        if r.id in _ROWS:
            raise ValueError(f"scorecard row {r.id!r} is registered twice")
        _ROWS[r.id] = r
        _MODULE[r.id] = module.rsplit(".", 1)[-1]


def _load() -> None:
    if not _loaded:
        _loaded.append(True)
        for m in MODULES:
            importlib.import_module(f"{__package__}.{m}")


def _order(r: Row) -> int:
    """Return the index of the module that registered ``r`` (rows keep their order within)."""
    mod = _MODULE.get(r.id, "")
    return MODULES.index(mod) if mod in MODULES else len(MODULES)


def rows() -> list[Row]:
    """Every row, in the thesis's order (the order of :data:`MODULES`, then registration)."""
    _load()
    return sorted(_ROWS.values(), key=_order)


def row(row_id: str) -> Row:
    """Return the row ``row_id``; ``ValueError`` listing the ids if unknown."""
    _load()
    if row_id not in _ROWS:
        import difflib

        near = difflib.get_close_matches(str(row_id), list(_ROWS), n=3)
        hint = f"did you mean {' or '.join(near)}? " if near else ""
        raise ValueError(f"unknown scorecard row {row_id!r}; {hint}rows: {', '.join(_ROWS)}")
    return _ROWS[row_id]
