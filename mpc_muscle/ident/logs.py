"""Rig logs as one record: uniformly sampled channels with units and the rig's settings.

A :class:`Log` is what identification, calibration and the replay plant read: the command
``u(k)`` [V] applied from ``t(k)`` to ``t(k+1)`` after the reading at ``t(k)`` (SPEC section
11), the readings at ``t(k)`` and the settings of the rig that produced them (load, valves,
supply pressure). :func:`read_log` makes one from a project run (a :class:`~mpc_muscle.sim.Run`
or anything with its attributes), a run's CSV / JSON pair, a plain CSV log or a MAT file.

Every reader first makes a :class:`LogTable` (named numeric columns with the units written
beside them); :meth:`LogTable.to_log` maps the columns onto the canonical channels
(:data:`ALIASES`, or ``channels=``), converts them to the canonical units (:data:`UNITS`) and
checks the time base, so the rules below hold for every format:

* a channel's unit comes from its header (``t [ms]``, ``p (kPa)``), else from ``units=``, else
  it is taken to be the canonical one; an unknown unit is an error;
* columns that are not channels (``mode``, ``status``, ``theta1`` ...) are ignored, also when
  they are not numeric;
* time stamps must be uniform: a gap (missing samples) or jitter is an error naming the column;
* a channel holding no value at all is left out (not measured); one with some NaN / inf is an
  error naming the column and the row.
"""

from __future__ import annotations

import os
from typing import Any

from ..exceptions import IdentificationError
from .data import read_table, run_table
from .table import ALIASES, CHANNELS, UNITS, Log, LogTable, split_header, unit_factor

__all__ = ["ALIASES", "CHANNELS", "UNITS", "Log", "LogTable", "read_log", "read_table",
           "split_header", "unit_factor"]


def read_log(source: Any, channels: dict[str, str | None] | None = None,
             Ts: float | None = None, *, units: dict[str, str] | None = None) -> Log:
    """Return ``source`` as a :class:`Log` (the rules of the module docstring).

    Parameters
    ----------
    source : Log, Run-like or path-like
        A :class:`Log` (returned as is), a project run (any object with ``t``, ``command``,
        ``measured`` and optionally ``pressure``, ``reference``, ``config``), or a file: a
        run's CSV (with its JSON beside it for the rig settings), a plain CSV log (units in the
        header, ``,`` ``;`` tab ``|`` or whitespace delimited) or a MAT file (v5, v7.3).
    channels : dict, optional
        Map from canonical channel name (or ``"t"``) to the column / variable name in the
        file; None leaves a channel out. Channels not given take the first column named like
        one of their :data:`ALIASES`.
    Ts : float, optional
        Sample period [s] for files without a time column (checked against one otherwise).
    units : dict, optional
        Units of columns whose header carries none (default: the canonical unit).

    Raises
    ------
    IdentificationError
        (a ``ValueError``) Unreadable source, unknown unit, gaps, non-uniform time, NaN in a
        channel, too few samples (the message names the log and the column).
    """
    if isinstance(source, Log):
        if Ts is not None and abs(Ts - source.Ts) > 1e-6 * source.Ts:
            raise IdentificationError(f"log {source.source!r}: Ts = {Ts:g} s disagrees with "
                                      f"the log's {source.Ts:g} s")
        return source
    if hasattr(source, "t") and hasattr(source, "command") and hasattr(source, "measured"):
        return run_table(source).to_log(channels, Ts, units)
    if isinstance(source, (str, os.PathLike)):
        return read_table(source).to_log(channels, Ts, units)
    raise IdentificationError(f"source: cannot read a log from {type(source).__name__} "
                              f"{source!r}")
