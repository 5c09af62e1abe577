"""An exported controller built for a Cortex-M core and replayed under QEMU (SPEC section 13).

:meth:`Export.cross_compile(target, float) <mpc_muscle.codegen.export.Export.cross_compile>`
builds ``NAME.c`` with ``arm-none-eabi-gcc`` (:data:`~mpc_muscle.codegen.export.CFLAGS`:
``-std=c99 -Wall -Wextra -Werror -pedantic -O2 -ffp-contract=off``, plus the core's flags),
a minimal startup (``templates/cross_startup.S.jinja``: vector table, FPU enabled, newlib's
rdimon ``_start``) and a semihosting harness (``templates/cross_harness.c.jinja``) into an ELF
for a QEMU machine of that core, linked with the toolchain's own script (``--specs=rdimon.specs``).
:meth:`Target.run_qemu` replays measurements and reference previews through it (files in and out
by semihosting) and returns the commands, statuses and instructions per step.

* ``float="single"`` (cores whose FPU is single precision) builds the same C with ``double``
  replaced by ``float`` (:func:`single_precision`), the math calls by their ``f`` forms and
  every literal within float's range by its float.
* Sizes: ``Target.size["flash"]`` is text + rodata + data initialisers, ``["ram"]`` data + bss
  (the state included) + the stack high-water mark of the step (painted stack), all of the
  full ELF minus the same harness linked without the controller, so the library code the
  controller pulls in (libm, the software double of a single-precision FPU) counts.
* Instructions: QEMU runs with ``-icount shift=6`` (each instruction advances the virtual clock
  64 ns) and the harness reads the SysTick (processor clock) around each call; a calibration
  loop of known length gives ticks per instruction. An instruction count, not cycles: QEMU is
  not cycle accurate, so cycles are an estimate (``instructions`` x about 1 on an M7 / M4F
  without wait states; more with flash wait states, divisions and soft double).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import atomic_write_text
from .._validate import one_of
from .cwriter import MODE_CODES, STATUS_CODES
from .templating import render

__all__ = ["FLOATS", "TARGETS", "Core", "QemuResult", "Target", "cross_compile",
           "single_precision"]


@dataclass(frozen=True)
class Core:
    """A Cortex-M core as built and emulated.

    ``flags``: the compiler's core flags; ``machine``: the QEMU board; ``base``: where its
    code RAM is (the vector table goes there); ``fpu``: "double" or "single"; ``clock_hz``:
    the clock of a typical part, for the fraction of a period.
    """

    name: str
    flags: tuple[str, ...]
    machine: str
    base: int
    fpu: str
    clock_hz: float
    part: str


#: the cores :meth:`Export.cross_compile` builds for
TARGETS: dict[str, Core] = {
    "cortex-m7": Core("cortex-m7", ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16",
                                    "-mfloat-abi=hard"), "mps2-an500", 0x0, "double",
                      480e6, "STM32H7 at 480 MHz"),
    "cortex-m4f": Core("cortex-m4f", ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                                      "-mfloat-abi=hard"), "mps2-an386", 0x0, "single",
                       168e6, "STM32F4 at 168 MHz"),
    "cortex-m33": Core("cortex-m33", ("-mcpu=cortex-m33", "-mthumb", "-mfpu=fpv5-sp-d16",
                                      "-mfloat-abi=hard"), "mps2-an505", 0x10000000, "single",
                       160e6, "STM32U5 at 160 MHz"),
}
#: the arithmetic of a build: "double" everywhere, or "single" (cores with a single FPU)
FLOATS = ("double", "single")
#: QEMU's -icount shift: 2**6 ns of virtual time per instruction
ICOUNT_SHIFT = 6
#: bytes of stack painted below the caller of the step
PAINT_BYTES = 32768
_MAGIC = 0x4D4D5131  # "MMQ1"
_SIZE_RE = re.compile(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+[0-9a-f]+\s+", re.M)


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pkg = "gcc-arm-none-eabi libnewlib-arm-none-eabi" if "gcc" in name or "size" in name \
            else "qemu-system-arm"
        raise ValueError(f"{name} not on PATH: a Cortex-M build needs it (Debian: apt-get "
                         f"install {pkg})")
    return path


def check_target(target: Any, float_: Any) -> Core:
    """Return the :class:`Core` of ``target``; ValueError naming the choices for bad names."""
    target = one_of("target", target, tuple(TARGETS))
    float_ = one_of("float", float_, tuple(FLOATS))
    core = TARGETS[target]
    if float_ == "single" and core.fpu == "double":
        single = [n for n, c in TARGETS.items() if c.fpu == "single"]
        fpu = core.flags[2].split("=")[1]
        raise ValueError(f"single precision (float='single', --float single) is for the "
                         f"cores with a single-precision FPU ({', '.join(single)}); {target} "
                         f"({fpu}) computes in double precision (float='double', the default)")
    return core


_HEX = re.compile(r"\b0[xX][0-9a-fA-F]*\.?[0-9a-fA-F]*[pP][+-]?\d+\b(?![fFlL])")
_DEC = re.compile(r"(?<![\w.])(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?(?![\w.])"
                  r"|(?<![\w.])\d+[eE][+-]?\d+(?![\w.])")
_MATH = re.compile(r"\b(fabs|sqrt|hypot|floor|ceil|copysign|exp|log|pow|fmin|fmax|fmod|sin|cos|"
                   r"tanh|atan2)\s*\(")
_FLT_MAX = float(np.finfo(np.float32).max)
_FLT_MIN = float(np.finfo(np.float32).tiny)


def _float_literal(m: re.Match[str]) -> str:
    text = m.group(0)
    v = float.fromhex(text) if text[:2].lower() == "0x" else float(text)
    if v == 0.0 or _FLT_MIN <= abs(v) <= _FLT_MAX:
        return text + "f"
    return text      # beyond float's normal range: stays a double (the comparison is in double)


def single_precision(text: str) -> str:
    """Return C ``text`` computing in ``float`` instead of ``double``.

    ``double`` -> ``float``, ``fabs`` -> ``fabsf`` ..., ``HUGE_VAL`` -> ``HUGE_VALF`` and every
    literal within float's normal range suffixed ``f`` (a literal beyond it, the guards' 1e300
    or 1e-160, stays a double, so those comparisons keep their meaning).
    """
    text = re.sub(r"\bdouble\b", "float", text)
    text = _MATH.sub(lambda m: f"{m.group(1)}f(", text)
    text = re.sub(r"\bHUGE_VAL\b", "HUGE_VALF", text)
    text = _HEX.sub(_float_literal, text)
    return _DEC.sub(_float_literal, text)


def _sizes(size_tool: str, elf: Path) -> tuple[int, int, int]:
    """``(text, data, bss)`` of ``elf`` (Berkeley format: text holds rodata)."""
    res = subprocess.run([size_tool, str(elf)], capture_output=True, text=True, check=True)
    m = _SIZE_RE.search(res.stdout)
    if m is None:  # pragma: no cover (another size format)
        raise RuntimeError(f"{size_tool}: cannot read {res.stdout!r}")
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


@dataclass
class QemuResult:
    """The replay of a loop on the target.

    Attributes
    ----------
    commands : ndarray or list of ValveMode
        The command per step [V] (On/Off: the valve mode).
    values : ndarray
        The returned doubles (On/Off: the mode codes -1, 0, 1).
    statuses : ndarray of str
    instructions : ndarray of float
        Instructions executed per call of ``NAME_step`` (NaN where the 24-bit SysTick
        wrapped: more than about 10 million instructions).
    stack_bytes : int
        Stack high-water mark of the step over the run [bytes].
    ticks_per_instruction : float
        SysTick ticks per instruction of the harness's calibration loop (2**6 ns x the SysTick
        clock under ``-icount shift=6``).
    """

    commands: Any
    values: NDArray[np.float64]
    statuses: NDArray[np.str_]
    instructions: NDArray[np.float64]
    stack_bytes: int
    target: str
    precision: str
    ticks_per_instruction: float

    def cycles_fraction(self, period_s: float, clock_hz: float) -> float:
        """Return the largest step's share of a period ``period_s`` [s] at ``clock_hz`` [Hz].

        An estimate: one cycle per instruction (QEMU counts instructions, not cycles).
        """
        if not (period_s > 0 and clock_hz > 0):
            raise ValueError(f"period_s [s] and clock_hz [Hz] must be > 0, got {period_s!r}, "
                             f"{clock_hz!r}")
        return float(np.nanmax(self.instructions)) / (period_s * clock_hz)


@dataclass
class Target:
    """An exported controller built for a Cortex-M core (:meth:`Export.cross_compile`).

    Attributes
    ----------
    target : str
    precision : str
        The ``float`` it was built with: "double" or "single".
    core : Core
    elf, baseline_elf : Path
        The harness with the controller, and without it (the sizes are the difference).
    static : dict
        ``text``, ``data``, ``bss`` of the controller (full ELF minus baseline) [bytes].
    command : list of str
        The compile command of the controller's source.
    """

    export: Any
    target: str
    precision: str
    core: Core
    elf: Path
    baseline_elf: Path
    static: dict[str, int]
    command: list[str]
    stack_bytes: int | None = None
    state_bytes: int | None = None
    timeout_s: float = 600.0
    _runs: int = field(default=0, repr=False)

    @property
    def size(self) -> dict[str, int]:
        """``{"flash": text + rodata + data, "ram": data + bss + stack}`` [bytes].

        The stack is the largest high-water mark of the runs so far; before the first
        :meth:`run_qemu` a 64-step probe (the reference's midpoint, a bad measurement
        among them) measures it.
        """
        if self.stack_bytes is None:
            n, H = 64, self.export.preview
            y = 40.0 + 10.0 * np.sin(np.arange(n) * 0.3)
            y[17] = math.nan
            self.run_qemu(y, np.full((n, H), 60.0))
        s = self.static
        return {"flash": s["text"] + s["data"],
                "ram": s["data"] + s["bss"] + int(self.stack_bytes or 0)}

    def summary(self) -> str:
        """One line: target, arithmetic, flash and RAM."""
        z = self.size
        return (f"{self.target} ({self.core.machine}, {self.precision}): flash {z['flash']} bytes, "
                f"RAM {z['ram']} bytes (stack {self.stack_bytes})")

    def run_qemu(self, measurements: ArrayLike, references: ArrayLike) -> QemuResult:
        """Replay ``measurements`` [mm] (n,) with ``references`` [mm] through the target.

        ``references``: one row of preview per step, shape (n, m) (m < preview extended with
        its last value, m > preview truncated), or (n,) one value per step. The values go to
        ``NAME_step`` as they are (NaN, inf and 1e300 included: the C's bad-input rule
        applies). The state starts from ``NAME_init``.
        """
        from ..valve_mode import ValveMode

        try:
            y = np.asarray(measurements, dtype=float)
            r = np.asarray(references, dtype=float)
        except (TypeError, ValueError) as e:
            raise ValueError(f"measurements and references must be real numbers [mm]: {e}") \
                from None
        if y.ndim != 1 or y.size == 0:
            raise ValueError(f"measurements must be a non-empty 1-d array [mm], got shape "
                             f"{y.shape}")
        n, H = y.size, int(self.export.preview)
        if r.ndim == 1 and r.shape[0] == n:
            r = r[:, None]
        if r.ndim != 2 or r.shape[0] != n or r.shape[1] == 0:
            raise ValueError(f"references must have one row of preview per step [mm], shape "
                             f"({n}, m) or ({n},), got {r.shape}")
        r = r[:, :H] if r.shape[1] >= H else np.hstack(
            [r, np.repeat(r[:, -1:], H - r.shape[1], axis=1)])
        qemu = _tool("qemu-system-arm")
        self._runs += 1
        with tempfile.TemporaryDirectory(prefix="run-", dir=self.elf.parent) as tmp:
            d = Path(tmp)
            np.ascontiguousarray(np.hstack([y[:, None], r]), dtype="<f8").tofile(d / "in.bin")
            cmd = [qemu, "-M", self.core.machine, "-nographic", "-semihosting",
                   "-icount", f"shift={ICOUNT_SHIFT}", "-kernel", str(self.elf)]
            try:
                res = subprocess.run(cmd, cwd=d, capture_output=True, text=True,
                                     timeout=self.timeout_s, stdin=subprocess.DEVNULL)
            except subprocess.TimeoutExpired as e:
                raise RuntimeError(f"{' '.join(cmd)}: no result after {self.timeout_s:g} s "
                                   f"({n} steps)") from e
            info_p = d / "info.bin"
            if res.returncode != 0 or not info_p.is_file():
                raise RuntimeError(f"{' '.join(cmd)} failed (exit {res.returncode}; a fault "
                                   f"ends the run with exit 1):\n{res.stdout[-2000:]}"
                                   f"{res.stderr[-2000:]}")
            info = np.fromfile(info_p, dtype="<u4")
            rec = np.fromfile(d / "out.bin", dtype=[("u", "<f8"), ("st", "<i4"), ("t", "<u4")])
        if info[0] != _MAGIC or int(info[1]) != n or rec.size != n:
            raise RuntimeError(f"the harness answered {int(info[1])} of {n} steps")
        stack, overflow, state, loop, empty, calib = (int(v) for v in info[2:8])
        if overflow:
            raise RuntimeError(f"the step used more than the {PAINT_BYTES} bytes of stack "
                               f"painted")
        per = (loop - empty) / calib          # SysTick ticks per instruction
        ticks = rec["t"].astype(float)
        instr = np.where(rec["t"] == 0xFFFFFFFF, math.nan, np.round((ticks - empty) / per))
        self.stack_bytes = max(self.stack_bytes or 0, stack)
        self.state_bytes = state
        values = rec["u"].astype(float)
        codes = rec["st"]
        statuses = np.array([STATUS_CODES.get(int(c), f"code {int(c)}") for c in codes])
        commands: Any = values
        if self.export.output == "mode":
            modes = {float(c): ValveMode(v) for c, v in MODE_CODES.items()}
            commands = [modes.get(float(v), v) for v in values]
        return QemuResult(commands, values, statuses, instr, stack, self.target, self.precision,
                          per)


def cross_compile(export: Any, target: str, float: str, cflags: tuple[str, ...]) -> Target:
    """Build ``export`` for ``target`` in ``float`` arithmetic with ``cflags`` plus the core's.

    ``cflags``: the host build's (:data:`~mpc_muscle.codegen.export.CFLAGS`, given by
    :meth:`Export.cross_compile <mpc_muscle.codegen.export.Export.cross_compile>`); see the
    module docstring.
    """
    from ..exceptions import CompileError

    core = check_target(target, float)
    gcc, size_tool = _tool("arm-none-eabi-gcc"), _tool("arm-none-eabi-size")
    build = export.directory / "build" / f"{target}-{float}"
    build.mkdir(parents=True, exist_ok=True)
    name = export.name
    include = export.directory
    src = export.sources[0]
    real = "double"
    if float == "single":
        include = build / "single"
        include.mkdir(exist_ok=True)
        for p in (export.header, src):
            atomic_write_text(include / p.name, single_precision(p.read_text()))
        src = include / src.name
        real = "float"
    harness = build / f"{name}_qemu.c"
    atomic_write_text(harness, render("cross_harness.c.jinja", {
        "P": name, "real": real, "preview": int(export.preview), "paint_bytes": PAINT_BYTES,
        "magic": f"0x{_MAGIC:08X}"}))
    startup = build / "cross_startup.S"
    atomic_write_text(startup, render("cross_startup.S.jinja", {
        "stack_top": f"0x{core.base + 0x400000:08X}", "vectors": 14}))
    flags = [*core.flags, *cflags, "-ffunction-sections", "-fdata-sections"]
    link = ["--specs=rdimon.specs", f"-Wl,--section-start=.vectors=0x{core.base:X}",
            f"-Wl,-Ttext-segment=0x{core.base + 0x8000:X}", "-Wl,--gc-sections",
            "-Wl,--undefined=mm_vectors", "-Wl,--no-warn-rwx-segments"]

    def run(cmd: list[str]) -> None:
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=build)
        if res.returncode != 0 or res.stderr.strip():
            raise CompileError(f"cross-compiling {name} for {target} ({float}) failed "
                               f"({' '.join(cmd)}):\n{res.stderr}{res.stdout}")

    obj = build / f"{name}.o"
    command = [gcc, *flags, f"-I{include}", "-c", "-o", str(obj), str(src)]
    run(command)
    elf, base_elf = build / f"{name}.elf", build / f"{name}_baseline.elf"
    run([gcc, *flags, f"-I{include}", *link, "-o", str(elf), str(startup), str(harness),
         str(obj), "-lm"])
    run([gcc, *flags, "-DMM_BASELINE", *link, "-o", str(base_elf), str(startup),
         str(harness), "-lm"])
    full, base = _sizes(size_tool, elf), _sizes(size_tool, base_elf)
    static = {k: a - b for k, a, b in zip(("text", "data", "bss"), full, base, strict=True)}
    t = Target(export, target, float, core, elf, base_elf, static, command)
    export.targets[(target, float)] = t
    return t

