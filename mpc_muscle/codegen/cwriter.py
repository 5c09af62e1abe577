"""Writing C99: exact number literals, constant tables, and the common controller interface.

Every generated controller has the same interface (the header, ``templates/header.h.jinja``,
rendered by :mod:`~mpc_muscle.codegen.templating`)::

    #define NAME_PREVIEW Hr                 /* reference preview read by step [samples] */
    typedef struct { ... } NAME_state;      /* all mutable state, fixed size */
    void   NAME_init(NAME_state *s);        /* = NAME_reset: the tables are static const */
    void   NAME_reset(NAME_state *s);
    double NAME_step(NAME_state *s, double y, const double *r, int *status);
    size_t NAME_table_bytes(void);          /* bytes of the constant tables */

``y`` is l(k) [mm], ``r`` the preview r(k+1) .. r(k+Hr) [mm] (the caller extends a shorter one
with its last value, as the Python controllers do), the return value the command [V] (for
the On/Off controllers the valve mode, :data:`MODE_CODES`) and ``*status`` one of
:data:`STATUS_CODES`. ``step`` allocates nothing and does no I/O.

Numbers are written as C99 hexadecimal floating literals (``float.hex``), so a table in C holds
the very doubles the Python controller computed with.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["MODE_CODES", "STATUS_CODES", "c_array", "c_double", "c_ident", "identifiers"]

#: status codes of ``NAME_step`` -> :class:`~mpc_muscle.controllers.base.StepInfo` status
STATUS_CODES = {0: "ok", 1: "bad_measurement", 2: "fallback", 3: "fast_path", 4: "solved",
                5: "unconstrained", 6: "outlier"}
#: valve-mode codes returned by the On/Off controllers' ``step`` (Table 5.5)
MODE_CODES = {-1: "discharge", 0: "keep", 1: "supply"}

_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,40}$")
#: C99 keywords (a prefix that is one would make ``int.h`` and ``INT_H``)
_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split())


def c_ident(name: str) -> str:
    """Validate ``name`` as a C identifier prefix (a letter, then letters, digits, ``_``).

    At most 41 characters, not a C99 keyword; a leading underscore is refused (identifiers
    reserved to the implementation).
    """
    if not isinstance(name, str) or not _IDENT.match(name) or name in _KEYWORDS:
        raise ValueError(f"name must be a C identifier that is not a keyword (a letter, then "
                         f"letters, digits and _, at most 41 characters), got {name!r}")
    return name


def c_double(x: float) -> str:
    """Return the double ``x`` as an exact C99 literal (hexadecimal floating constant).

    Negative values are parenthesised (safe in macros); the decimal value follows as a
    comment, e.g. ``0x1.7c00000000000p+6 /* 95 */``.
    """
    x = float(x)
    if math.isnan(x):
        return "(0.0 / 0.0)"
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "(-HUGE_VAL)"
    h = x.hex()
    return f"{'(' + h + ')' if x < 0 else h} /* {x:.17g} */"


def c_array(ctype: str, name: str, values: ArrayLike, *,
            per_line: int = 4) -> str:
    """Return ``static const ctype name[n] = {...};`` (row-major) with exact doubles."""
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        a = np.zeros(1)        # C99 has no zero-length arrays
    items = [c_double(v) if ctype == "double" else str(int(v)) for v in a]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    body = ",\n    ".join(lines)
    return f"static const {ctype} {name}[{a.size}] = {{\n    {body}\n}};\n"


_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\])*\"|'(?:\\.|[^'\\])*'", re.S)
_WORD = re.compile(r"\b[A-Za-z_][A-Za-z0-9_]*\b")


def identifiers(text: str) -> set[str]:
    """Return the identifiers of C ``text`` (comments, string and character literals left out)."""
    return set(_WORD.findall(_COMMENT.sub(" ", text)))
