"""CasADi functions as C for the generated controllers (``casadi.CodeGenerator``).

CasADi writes every function with the signature
``int f(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``
and leaves unused parameters unmarked, so ``-Wextra -Werror`` refuses the file (a known
limitation, casadi issues #1875 and #2014; acados works around it the same way). The generated
text is completed here with ``(void)`` casts of the unused parameters, nothing else is changed.
:func:`casadi_source` returns the source and the work sizes the caller's static arrays need.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["PREFIX_MARK", "CasadiSource", "casadi_source"]

#: the prefix CasADi writes the symbols with when none is given; a template puts the export's
#: own prefix in with :meth:`CasadiSource.text_for` (CasADi generates once, the export renders
#: twice: for the clash check and for the files)
PREFIX_MARK = "zqxCASADIzqx"

_SIGNATURE = re.compile(r"^(?P<head>(?:static |CASADI_SYMBOL_EXPORT )?\w[\w ]*\**\s*"
                        r"(?P<fname>\w+)\((?P<params>[^)]*)\)\s*\{)\s*$")


@dataclass(frozen=True)
class CasadiSource:
    """A CasADi function as C: ``text`` (no header needed), its entry name and work sizes.

    ``text`` and ``name`` are written with ``prefix``; :meth:`text_for` / :meth:`name_for`
    give them for another prefix (in a template: ``{{ cs.text_for(P) }}``).
    """

    text: str
    name: str
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int
    prefix: str = PREFIX_MARK

    def text_for(self, prefix: str) -> str:
        """Return :attr:`text` with the symbols prefixed by ``prefix``."""
        return self.text.replace(self.prefix, prefix)

    def name_for(self, prefix: str) -> str:
        """Return the entry point's name for the prefix ``prefix``."""
        return self.name.replace(self.prefix, prefix)


def _mark_unused(text: str) -> str:
    """Insert ``(void)p;`` after the opening brace of each function for parameters it never uses."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        out.append(line)
        m = _SIGNATURE.match(line)
        if m and m.group("params").strip() not in ("", "void"):
            # the body: up to the closing brace in column 0
            j = i + 1
            while j < len(lines) and lines[j] != "}":
                j += 1
            body = "\n".join(lines[i + 1:j])
            for p in m.group("params").split(","):
                pname = re.findall(r"\w+", p)[-1]
                if not re.search(rf"\b{pname}\b", body):
                    out.append(f"  (void){pname};")
        i += 1
    return "\n".join(out) + "\n"


def casadi_source(fn: Any, prefix: str = PREFIX_MARK) -> CasadiSource:
    """C source of the CasADi Function ``fn``, its symbols prefixed by ``prefix``.

    The function is renamed ``{prefix}_{fn.name()}``; internal helpers are ``static``.
    """
    name = f"{prefix}_{fn.name()}"
    import casadi as ca

    # the same graph under the prefixed name, as scalar expressions (SX)
    ins = [ca.SX.sym(f"i{k}", fn.size1_in(k), fn.size2_in(k)) for k in range(fn.n_in())]
    g = ca.Function(name, ins, fn.call(ins))
    with tempfile.TemporaryDirectory() as d:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_real": "double",
                                            "casadi_int": "int", "prefix": f"{prefix}_cs_",
                                            "with_mem": False, "with_export": False})
        cg.add(g)
        cg.generate(str(Path(d)) + "/")
        text = (Path(d) / f"{name}.c").read_text()
    return CasadiSource(_mark_unused(text), name, int(g.sz_arg()), int(g.sz_res()),
                        int(g.sz_iw()), int(g.sz_w()), prefix)
