"""Writing C99: exact number literals, constant tables, and the common controller interface.

Every generated controller has the same interface (the header written by
:func:`header_text`)::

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
from collections.abc import Iterable

import numpy as np

from ..controllers.base import MAX_MEASUREMENT, MAX_REFERENCE

__all__ = ["MODE_CODES", "STATUS_CODES", "c_array", "c_double", "c_ident", "header_text",
           "identifiers", "status_defines", "step_source"]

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


def c_array(ctype: str, name: str, values: Iterable[float] | np.ndarray, *,
            per_line: int = 4) -> str:
    """Return ``static const ctype name[n] = {...};`` (row-major) with exact doubles."""
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        a = np.zeros(1)        # C99 has no zero-length arrays
    items = [c_double(v) if ctype == "double" else str(int(v)) for v in a]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    body = ",\n    ".join(lines)
    return f"static const {ctype} {name}[{a.size}] = {{\n    {body}\n}};\n"


def status_defines(prefix: str) -> str:
    """``#define PREFIX_STATUS_...`` lines for :data:`STATUS_CODES`."""
    return "".join(f"#define {prefix}_STATUS_{s.upper()} {c}\n" for c, s in STATUS_CODES.items())


def header_text(prefix: str, state_fields: str, preview: int, doc: str, *,
                output: str = "voltage", Ts: float = math.nan, u_min: float = -10.0,
                u_max: float = 10.0) -> str:
    """Return the header of a generated controller; ``state_fields`` is the struct body."""
    g = prefix.upper() + "_H"
    if output == "mode":
        out = (f"#define {prefix}_MODE_DISCHARGE (-1)\n#define {prefix}_MODE_KEEP 0\n"
               f"#define {prefix}_MODE_SUPPLY 1\n")
        ret = (f"the valve mode ({prefix}_MODE_DISCHARGE, {prefix}_MODE_KEEP or "
               f"{prefix}_MODE_SUPPLY) as a double")
    else:
        out = (f"#define {prefix}_U_MIN {c_double(u_min)}  /* command bounds [V] */\n"
               f"#define {prefix}_U_MAX {c_double(u_max)}\n")
        ret = f"the command u(k) [V], within [{prefix}_U_MIN, {prefix}_U_MAX]"
    return f"""/* {prefix}.h: {doc}
 * Generated by mpc_muscle.codegen (C99, no allocation, no I/O in step).
 *
 * Call {prefix}_step once per sampling period {prefix}_TS [s]:
 *   y       l(k), the measured displacement [mm]; NaN, +-inf or |y| > {prefix}_Y_MAX is a
 *           bad measurement: the step returns the Python controller's safe command (hold the
 *           last command, or Keep) with status {prefix}_STATUS_BAD_MEASUREMENT;
 *   r       the reference preview r(k+1) .. r(k+{prefix}_PREVIEW) [mm] (extend a shorter one
 *           with its last value); a value that is NaN, +-inf or beyond +-{prefix}_R_MAX in
 *           any slot, which the Python controllers refuse with ValueError, gives the safe
 *           command (the last command held, or Keep) and {prefix}_STATUS_FALLBACK here, and
 *           the state is left as it was (the next step is as if this one had not happened);
 *   status  (must not be NULL) receives one of the {prefix}_STATUS_* codes below;
 *   returns {ret}.
 * A status other than OK means the command is the controller's own fallback (the last
 * command held, or Keep), not the rig's safe state: a caller that must stop acts on the
 * status (the real-time loop commands 0 V / Keep on any fault).
 * Do not compile with -ffast-math: the bad-input tests rely on IEEE NaN comparisons.
 * Compile with -ffp-contract=off (gcc's default outside ISO mode contracts a * b + c into
 * fused multiply-adds): the Python controllers' arithmetic is mirrored operation for
 * operation, and bit-equality (MRAC, predictive On/Off) needs every product rounded.
 */
#ifndef {g}
#define {g}

#include <stddef.h>

#ifdef __cplusplus
extern "C" {{
#endif

#define {prefix}_PREVIEW {preview}
#define {prefix}_TS {c_double(Ts)}  /* sampling period [s] */
#define {prefix}_Y_MAX {c_double(MAX_MEASUREMENT)}  /* largest |y| measured [mm] */
#define {prefix}_R_MAX {c_double(MAX_REFERENCE)}  /* largest |r| accepted [mm] */
{out}{status_defines(prefix)}
typedef struct {{
{state_fields}}} {prefix}_state;

void {prefix}_init({prefix}_state *s);
void {prefix}_reset({prefix}_state *s);
double {prefix}_step({prefix}_state *s, double y, const double *r, int *status);
size_t {prefix}_table_bytes(void);

#ifdef __cplusplus
}}
#endif

#endif
"""


def step_source(output: str, safe: str) -> str:
    """Return the public ``@P@_step``: the header's reference rule, then ``step_core``.

    Every preview value must lie within ``+-@P@_R_MAX`` (a NaN fails the test); otherwise the
    step returns the safe command -- ``safe``, a C expression of the state ``s`` without side
    effects (the last command [V], clipped to the bounds), or Keep for the On/Off controllers
    -- with ``STATUS_FALLBACK``, before anything in the state is touched.
    """
    if output == "mode":
        ret = "(double)@P@_MODE_KEEP"
        fn = ""
    else:
        ret = "safe_command(s)"
        fn = f"""
/* the safe command of a refused reference: the last command, within the bounds */
static double safe_command(const @P@_state *s)
{{
    double u = {safe};
    return u < @P@_U_MIN ? @P@_U_MIN : (u > @P@_U_MAX ? @P@_U_MAX : u);
}}
"""
    return fn + f"""
/* the header's reference rule, before the state is touched; then the controller */
double @P@_step(@P@_state *s, double y, const double *r, int *status)
{{
    int i;
    for (i = 0; i < @P@_PREVIEW; ++i) {{
        if (!(r[i] >= -@P@_R_MAX && r[i] <= @P@_R_MAX)) {{
            *status = @P@_STATUS_FALLBACK;
            return {ret};
        }}
    }}
    return step_core(s, y, r, status);
}}
"""


_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*|\"(?:\\.|[^\"\\])*\"|'(?:\\.|[^'\\])*'", re.S)
_WORD = re.compile(r"\b[A-Za-z_][A-Za-z0-9_]*\b")


def identifiers(text: str) -> set[str]:
    """Return the identifiers of C ``text`` (comments, string and character literals left out)."""
    return set(_WORD.findall(_COMMENT.sub(" ", text)))
