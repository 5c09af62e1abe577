"""Modbus register maps: which register holds which sensor or valve, and how to scale it.

A map is a TOML file (the built-in ``"labjack-t7"`` is ``maps/labjack-t7.toml`` in this
package; copy it to start a lab's own)::

    name = "my-daq"
    unit_id = 1                # the Modbus unit (slave) id
    word_order = "big"         # 32-bit values: high word at the lower address ("big") or not
    read_function = "holding"  # "holding" (code 3) or "input" (code 4) registers

    [channels.displacement]    # a Measurement field: displacement (required), pressure,
    address = 0                # flow_in, flow_out, flex, force, volume_in, volume_out
    type = "float32"           # float32 | uint32 | int32 | uint16 | int16
    direction = "input"
    scale = 20.0               # value [unit] = scale * raw + offset
    offset = 0.0
    unit = "mm"

    [channels.command]         # the valve command [V] (or valve_in / valve_out: its halves)
    address = 1000
    type = "float32"
    direction = "output"
    scale = 4.0                # command [V] = 4 * DAC [V] - 10: DAC 0..5 V is -10..10 V
    offset = -10.0
    raw_min = 0.0              # the output's range in register units (a DAC's 0..5 V)
    raw_max = 5.0

    [[init]]                   # registers written once when the driver first connects
    address = 44000
    type = "uint32"
    value = 0

Registers are 16-bit, big-endian within each register (Modbus); a 32-bit value takes two
consecutive registers. Every error in a map is a ``ValueError`` naming the file, the channel
and the key.
"""

from __future__ import annotations

import math
import struct
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from .._validate import close_names, one_of

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["BUILT_IN_MAPS", "INPUT_FIELDS", "OUTPUT_NAMES", "Channel", "RegisterMap",
           "load_map"]

#: Measurement fields a map may read (``displacement`` is required)
INPUT_FIELDS = ("displacement", "pressure", "flow_in", "flow_out", "flex", "force",
                "volume_in", "volume_out")
#: output channels: the whole command, or its inlet / outlet halves (u > 0 / u < 0)
OUTPUT_NAMES = ("command", "valve_in", "valve_out")
#: built-in maps (name -> file in ``mpc_muscle/realtime/maps``)
BUILT_IN_MAPS = {"labjack-t7": "labjack-t7.toml"}

_TYPES = {"float32": (2, "f"), "uint32": (2, "I"), "int32": (2, "i"),
          "uint16": (1, "H"), "int16": (1, "h")}
_CHANNEL_KEYS = ("address", "type", "direction", "scale", "offset", "unit", "raw_min",
                 "raw_max", "note")
_TOP_KEYS = ("name", "unit_id", "word_order", "read_function", "channels", "init", "note")
_MAX_BLOCK = 120     # registers per request (Modbus allows 125 read / 123 written)


@dataclass(frozen=True)
class Channel:
    """One register (pair): ``value [unit] = scale * raw + offset``."""

    name: str
    address: int
    type: str
    direction: str
    scale: float = 1.0
    offset: float = 0.0
    unit: str = "-"
    raw_min: float = -math.inf
    raw_max: float = math.inf

    @property
    def count(self) -> int:
        """Number of 16-bit registers."""
        return _TYPES[self.type][0]

    @property
    def value_range(self) -> tuple[float, float]:
        """The range [unit] the raw range maps to (ordered)."""
        a = self.scale * self.raw_min + self.offset
        b = self.scale * self.raw_max + self.offset
        return (min(a, b), max(a, b))


def _words(raw: bytes, big: bool) -> list[int]:
    words = [int.from_bytes(raw[i:i + 2], "big") for i in range(0, len(raw), 2)]
    return words if big else words[::-1]


def encode_raw(kind: str, raw: float, big_word_order: bool = True) -> list[int]:
    """Return the registers holding ``raw`` as ``kind`` (integers rounded, range checked)."""
    n, code = _TYPES[kind]
    if code == "f":
        return _words(struct.pack(">f", raw), big_word_order)
    if not math.isfinite(raw):
        raw = 0.0
    value = round(raw)
    bits = 16 * n
    lo, hi = (0, 2 ** bits - 1) if code.isupper() else (-2 ** (bits - 1), 2 ** (bits - 1) - 1)
    if not lo <= value <= hi:
        raise ValueError(f"raw value {raw!r} does not fit a {kind} register ([{lo}, {hi}])")
    return _words(struct.pack(">" + code, value), big_word_order)


def decode_raw(kind: str, regs: list[int], big_word_order: bool = True) -> float:
    """Return the raw value of ``kind`` held in ``regs``."""
    words = list(regs) if big_word_order else list(regs)[::-1]
    data = b"".join(int(w).to_bytes(2, "big") for w in words)
    return float(struct.unpack(">" + _TYPES[kind][1], data)[0])


class RegisterMap:
    """A validated register map (see the module docs for the TOML form).

    Attributes
    ----------
    name : str
    unit_id : int
    big_word_order : bool
    read_function : str
        ``"holding"`` or ``"input"``.
    inputs, outputs : dict[str, Channel]
    init : list[(address, type, value)]
    source : str
        Where the map came from (the file, or ``built-in 'labjack-t7'``).
    """

    def __init__(self, doc: dict[str, Any], source: str = "<map>") -> None:
        self.source = source
        where = f"register map {source}"
        for key in doc:
            if key not in _TOP_KEYS:
                raise ValueError(f"{where}: unknown key {key!r}{_hint(key, _TOP_KEYS)}")
        self.name = str(doc.get("name", Path(source).stem))
        self.unit_id = _int(where, "unit_id", doc.get("unit_id", 1), 0, 255)
        order = one_of(f"{where}: word_order", doc.get("word_order", "big"), ("big", "little"))
        self.big_word_order = order == "big"
        self.read_function = one_of(f"{where}: read_function",
                                    doc.get("read_function", "holding"), ("holding", "input"))
        channels = doc.get("channels")
        if not isinstance(channels, dict) or not channels:
            raise ValueError(f"{where}: needs a [channels] table (at least displacement and "
                             f"command)")
        self.inputs: dict[str, Channel] = {}
        self.outputs: dict[str, Channel] = {}
        for name, spec in channels.items():
            ch = _channel(where, name, spec)
            (self.inputs if ch.direction == "input" else self.outputs)[name] = ch
        if "displacement" not in self.inputs:
            raise ValueError(f"{where}: needs an input channel 'displacement' (the "
                             f"potentiometer [mm])")
        names = set(self.outputs)
        if names not in ({"command"}, {"valve_in", "valve_out"}):
            raise ValueError(f"{where}: the outputs must be 'command' alone or 'valve_in' and "
                             f"'valve_out' together, got {sorted(names)}")
        for ch in self.outputs.values():
            if not (math.isfinite(ch.raw_min) and math.isfinite(ch.raw_max)):
                raise ValueError(f"{where}: output channel {ch.name!r} needs raw_min and "
                                 f"raw_max (the output's range, e.g. a DAC's 0..5 V)")
            lo, hi = ch.value_range
            if not lo <= 0.0 <= hi:
                raise ValueError(f"{where}: output channel {ch.name!r} cannot command 0 V (the "
                                 f"safe state): its range is [{lo:g}, {hi:g}] [{ch.unit}]")
            if ch.name != "command" and not hi > 0.0:
                raise ValueError(f"{where}: output channel {ch.name!r} cannot open its valve: "
                                 f"its range is [{lo:g}, {hi:g}] [{ch.unit}] (it takes the "
                                 f"command's magnitude, >= 0: check the sign of its scale)")
        self.init = [_init(where, i, e) for i, e in enumerate(doc.get("init", []))]
        _no_overlap(where, [*self.inputs.values(), *self.outputs.values()])
        self.input_blocks = _blocks(sorted(self.inputs.values(), key=lambda c: c.address))
        self.output_blocks = _blocks(sorted(self.outputs.values(), key=lambda c: c.address))

    @property
    def command_range(self) -> tuple[float, float]:
        """The valve command range [V] the outputs can express."""
        if "command" in self.outputs:
            return self.outputs["command"].value_range
        return (-self.outputs["valve_out"].value_range[1], self.outputs["valve_in"].value_range[1])

    def to_raw(self, ch: Channel, value: float) -> float:
        """Return the register value of ``value`` [unit] on ``ch``."""
        return (value - ch.offset) / ch.scale

    def encode(self, ch: Channel, value: float) -> list[int]:
        """Return the registers holding ``value`` [unit] on ``ch``."""
        return encode_raw(ch.type, self.to_raw(ch, value), self.big_word_order)

    def decode(self, ch: Channel, regs: list[int]) -> float:
        """Return the value [unit] on ``ch`` held in ``regs``."""
        return ch.scale * decode_raw(ch.type, regs, self.big_word_order) + ch.offset

    def output_values(self, command: float) -> dict[str, float]:
        """Return the value [V] each output channel takes for valve ``command`` [V]."""
        if "command" in self.outputs:
            return {"command": command}
        return {"valve_in": max(command, 0.0), "valve_out": max(-command, 0.0)}


def _hint(key: str, names: tuple[str, ...]) -> str:
    near = close_names(key, list(names), 1)
    return f"; did you mean {near[0]!r}?" if near else f" (allowed: {', '.join(names)})"


def _int(where: str, key: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{where}: {key} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def _channel(where: str, name: str, spec: Any) -> Channel:
    here = f"{where}: channel {name!r}"
    if not isinstance(spec, dict):
        raise ValueError(f"{here} must be a table")
    for key in spec:
        if key not in _CHANNEL_KEYS:
            raise ValueError(f"{here}: unknown key {key!r}{_hint(key, _CHANNEL_KEYS)}")
    if "direction" not in spec:
        raise ValueError(f"{here}: needs a direction ('input' or 'output')")
    direction = one_of(f"{here}: direction", spec.get("direction"), ("input", "output"))
    if direction == "input" and name in OUTPUT_NAMES:
        raise ValueError(f"{here}: {name!r} is an output channel (the valve command is "
                         f"written): direction = \"output\"")
    if direction == "output" and name in INPUT_FIELDS:
        raise ValueError(f"{here}: {name!r} is an input channel (a measurement is read): "
                         f"direction = \"input\"")
    allowed = INPUT_FIELDS if direction == "input" else OUTPUT_NAMES
    one_of(f"{here}: an {direction} channel", name, tuple(allowed))
    kind = one_of(f"{here}: type", spec.get("type"), tuple(_TYPES))
    if "address" not in spec:
        raise ValueError(f"{here}: needs an address (0..65535)")
    address = _int(here, "address", spec["address"], 0, 65536 - _TYPES[kind][0])
    scale = _number(here, "scale", spec.get("scale", 1.0))
    if scale == 0.0:
        raise ValueError(f"{here}: scale must not be 0 (value [unit] = scale * raw + offset)")
    offset = _number(here, "offset", spec.get("offset", 0.0))
    raw_min = _number(here, "raw_min", spec["raw_min"]) if "raw_min" in spec else -math.inf
    raw_max = _number(here, "raw_max", spec["raw_max"]) if "raw_max" in spec else math.inf
    if not raw_min < raw_max:
        raise ValueError(f"{here}: raw_min ({raw_min:g}) must be below raw_max ({raw_max:g})")
    for key, raw in (("raw_min", raw_min), ("raw_max", raw_max)):
        if math.isfinite(raw) and _TYPES[kind][1] != "f":
            try:
                encode_raw(kind, raw)
            except ValueError:
                bits = 16 * _TYPES[kind][0]
                lo, hi = ((0, 2 ** bits - 1) if _TYPES[kind][1].isupper()
                          else (-2 ** (bits - 1), 2 ** (bits - 1) - 1))
                raise ValueError(f"{here}: {key} ({raw:g}) does not fit a {kind} register "
                                 f"([{lo}, {hi}])") from None
    unit = spec.get("unit", "V" if direction == "output" else "-")
    if not isinstance(unit, str):
        raise ValueError(f"{here}: unit must be a string, got {unit!r}")
    return Channel(name, address, kind, direction, scale, offset, unit, raw_min, raw_max)


def _init(where: str, i: int, entry: Any) -> tuple[int, str, float]:
    here = f"{where}: init[{i}]"
    if not isinstance(entry, dict) or set(entry) - {"address", "type", "value", "note"}:
        raise ValueError(f"{here} must be a table of address, type, value (and note)")
    kind = one_of(f"{here}: type", entry.get("type"), tuple(_TYPES))
    address = _int(here, "address", entry.get("address"), 0, 65536 - _TYPES[kind][0])
    value = _number(here, "value", entry.get("value"))
    encode_raw(kind, value)        # fits the type
    return address, kind, value


def _no_overlap(where: str, channels: list[Channel]) -> None:
    taken: dict[int, str] = {}
    for ch in channels:
        for a in range(ch.address, ch.address + ch.count):
            if a in taken:
                raise ValueError(f"{where}: channels {taken[a]!r} and {ch.name!r} both use "
                                 f"register {a}")
            taken[a] = ch.name


def _blocks(channels: list[Channel]) -> list[tuple[int, int, list[Channel]]]:
    """Contiguous runs of registers: (first address, count, channels) per request."""
    out: list[tuple[int, int, list[Channel]]] = []
    for ch in channels:
        if out:
            start, count, chs = out[-1]
            if ch.address == start + count and count + ch.count <= _MAX_BLOCK:
                out[-1] = (start, count + ch.count, [*chs, ch])
                continue
        out.append((ch.address, ch.count, [ch]))
    return out


def load_map(register_map: Any) -> RegisterMap:
    """Return the :class:`RegisterMap` for a built-in name, a TOML path or a ``RegisterMap``."""
    if isinstance(register_map, RegisterMap):
        return register_map
    if isinstance(register_map, str) and register_map in BUILT_IN_MAPS:
        text = (resources.files(__package__) / "maps" / BUILT_IN_MAPS[register_map]).read_text(
            encoding="utf-8")
        return RegisterMap(tomllib.loads(text), f"built-in {register_map!r}")
    if not isinstance(register_map, (str, Path)):
        raise ValueError(f"register_map must be a built-in map's name "
                         f"({', '.join(map(repr, BUILT_IN_MAPS))}) or the path of a TOML map, "
                         f"got {register_map!r}")
    path = Path(register_map)
    if not path.is_file():
        raise ValueError(f"register_map {str(register_map)!r} is neither a built-in map "
                         f"({', '.join(BUILT_IN_MAPS)}) nor a TOML file")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"register map {path}: not valid TOML: {exc}") from None
    return RegisterMap(doc, str(path))
