"""Sweep grids: the cartesian product of a few axes over a base configuration, built lazily.

:class:`Grid` is a read-only sequence whose points are made on demand (``grid[i]``, or in
order by iterating), so a grid of 10^6 points costs the memory of its axes, not of 10^6
configurations; :func:`grid` is the same points as a list. :func:`parse_grid` reads the
``--grid NAME=V1,V2`` items of ``mpc-muscle sweep``. A sweep refuses more than
:data:`MAX_RUNS` configurations unless asked (``run_sweep(max_runs=)``, ``--max-runs``).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any, overload

from .config import ALIASES, SECTIONS, default_config, parse_literal

__all__ = ["MAX_RUNS", "Grid", "axis_path", "grid", "parse_grid"]

#: the most configurations a sweep runs unless asked for more (``max_runs=``,
#: ``--max-runs``): about an hour and a half of 30 s runs on two cores, and the rows of the
#: result (a few kB each) are held in memory
MAX_RUNS = 10_000


def axis_path(name: str) -> tuple[str | None, str]:
    """Return ``(section, key)`` of axis ``name`` (an alias or a dotted path); ``ValueError``."""
    if name in ALIASES:
        return ALIASES[name]
    if "." in name:
        section, key = name.split(".", 1)
        if section in SECTIONS and key:
            return section, key
    raise ValueError(f"unknown sweep axis {name!r}: use one of {sorted(ALIASES)} or a dotted "
                     f"path such as 'controller.du_max', 'plant.noise_std', "
                     f"'reference.amplitude'")


class Grid(Sequence[dict[str, Any]]):
    """Cartesian product of ``axes`` over ``base``, one configuration per point, made on demand.

    Parameters
    ----------
    base : dict, optional
        Configuration every point starts from (default
        :func:`~mpc_muscle.sweep.config.default_config`).
    **axes : sequence or scalar
        Axis name -> values. Names are the short aliases of :data:`ALIASES` (``Hp``, ``R``,
        ``load`` [kg], ``frequency`` [Hz], ``controller`` (kind), ``seed`` ...) or dotted
        paths (``controller.du_max``). A scalar (or a string) is a one-value axis.

    ``len(grid)`` is ``prod(len(values))``; point ``i`` has the last axis varying fastest.
    Every point is a fresh copy. A kind axis (``controller``, ``plant``, ``reference``) starts
    its section afresh, so parameters of the base's kind do not leak into another kind.
    ``axes`` holds the axes as lists (for naming a point: :meth:`point`).
    """

    def __init__(self, base: Mapping[str, Any] | None = None, **axes: Any) -> None:
        self.base = default_config() if base is None else copy.deepcopy(dict(base))
        self._names = list(axes)
        self._paths = [axis_path(name) for name in self._names]
        _same_parameter(dict(zip(self._names, self._paths, strict=True)))
        # kinds are applied first at every point so that they start their section afresh
        self._order = sorted(range(len(self._names)), key=lambda i: self._paths[i][1] != "kind")
        self.axes: dict[str, list[Any]] = {}
        for n in self._names:
            v = axes[n]
            if isinstance(v, (str, bytes)) or not isinstance(v, Iterable):
                v = [v]
            v = list(v)
            if not v:
                raise ValueError(f"sweep axis {n!r} has no values")
            self.axes[n] = v
        self._len = math.prod(len(v) for v in self.axes.values())

    def __len__(self) -> int:
        return self._len

    def _make(self, point: Sequence[Any]) -> dict[str, Any]:
        cfg = copy.deepcopy(self.base)
        for i in self._order:
            section, key = self._paths[i]
            v = copy.deepcopy(point[i])
            if section is None:
                cfg[key] = v
                continue
            sec = dict(cfg.get(section) or {})
            if key == "kind" and sec.get("kind") != v:
                sec = {}
            sec[key] = v
            cfg[section] = sec
        return cfg

    def values_at(self, i: int) -> list[Any]:
        """Return the axis values of point ``i`` (in the order of the axes)."""
        if not -self._len <= i < self._len:
            raise IndexError(f"grid point {i} of {self._len}")
        i %= max(self._len, 1)
        out = []
        for vals in reversed(list(self.axes.values())):
            i, j = divmod(i, len(vals))
            out.append(vals[j])
        return out[::-1]

    def point(self, i: int) -> str:
        """Return ``"Hp=4, R=0.1"``: the axis values of point ``i`` as text."""
        from .tidy import cell

        pairs = zip(self.axes, self.values_at(i), strict=True)
        return ", ".join(f"{n}={cell(v)}" for n, v in pairs)

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...

    @overload
    def __getitem__(self, i: slice) -> list[dict[str, Any]]: ...

    def __getitem__(self, i: int | slice) -> dict[str, Any] | list[dict[str, Any]]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self._len))]
        return self._make(self.values_at(int(i)))

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for point in itertools.product(*self.axes.values()):
            yield self._make(point)


def grid(base: Mapping[str, Any] | None = None, *, allow_large: bool = False,
         **axes: Any) -> list[dict[str, Any]]:
    """Cartesian product of ``axes`` over ``base`` as a list (see :class:`Grid`).

    More than :data:`MAX_RUNS` points are refused (``ValueError`` naming the size and the
    limit) unless ``allow_large``; :class:`Grid` gives any size without building the points.

    Returns
    -------
    list of dict
        ``prod(len(values))`` configurations; the last axis varies fastest.

    Examples
    --------
    >>> len(grid(Hp=[4, 5, 6], R=[0.01, 0.1, 1.0], load=[0.0, 3.5]))
    18
    """
    g = Grid(base, **axes)
    if len(g) > MAX_RUNS and not allow_large:
        raise ValueError(f"the grid has {len(g):,} points, more than {MAX_RUNS:,} (MAX_RUNS): "
                         f"pass allow_large=True, or use Grid(...) to make the points on "
                         f"demand")
    return list(g)


def _split_top(s: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in s:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


def _value(s: str) -> Any:
    low = s.lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    return parse_literal(s)


def _same_parameter(paths: Mapping[str, tuple[str | None, str]]) -> None:
    """Refuse two axis names of one parameter (``load`` and ``load_kg``, ``Hp`` and ...).

    The later one would silently win at every point (``controller.Hp`` beside ``Hp``).
    """
    seen: dict[tuple[str | None, str], str] = {}
    for name, path in paths.items():
        if path in seen:
            where = ".".join(x for x in path if x)
            raise ValueError(f"sweep axes {seen[path]!r} and {name!r} name the same parameter "
                             f"({where}): give one of them")
        seen[path] = name


def parse_grid(specs: Sequence[str]) -> dict[str, list[Any]]:
    """``["Hp=4,5,6", "R=0.01,0.1"]`` -> ``{"Hp": [4, 5, 6], "R": [0.01, 0.1]}``.

    Values are ints, floats, ``true``/``false``, ``none``, JSON lists (``Q=[1,1,2],[1,1,1]``)
    or strings; the names are checked against :data:`ALIASES` / dotted paths.
    """
    axes: dict[str, list[Any]] = {}
    for spec in specs:
        name, sep, vals = spec.partition("=")
        name = name.strip()
        if not sep or not name or not vals.strip():
            raise ValueError(f"bad --grid item {spec!r}: write NAME=V1,V2,... "
                             f"(e.g. Hp=4,5,6)")
        axis_path(name)
        if name in axes:
            raise ValueError(f"--grid axis {name!r} given twice")
        axes[name] = [_value(v) for v in _split_top(vals)]
    _same_parameter({n: axis_path(n) for n in axes})
    return axes
