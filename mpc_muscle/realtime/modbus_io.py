"""A Modbus TCP DAQ as the loop's device: :class:`ModbusIO` on pymodbus's synchronous client.

``ModbusIO(host, port=502, register_map="labjack-t7")`` implements the loop's
:class:`~.devices.IODevice` protocol. Each ``read()`` reads the map's input registers (one
request per contiguous block: AIN0-AIN1, the two DIO_EF counters) and returns a
:class:`~mpc_muscle.rig.measurement.Measurement` stamped with the clock time the request was
sent (the DAQ samples on request, so the sample is no older than that; the loop's
``sample_time_origin`` check turns a reply that arrives in a later period into a ``"stale"``
fault). ``write(command)`` writes the valve command [V] through the map's scale (the LabJack
map: ``DAC0 = (u + 10) / 4``, 0..5 V); ``safe_state()`` writes 0 V and never raises.

The built-in LabJack T7 map (``maps/labjack-t7.toml``) uses LabJack's documented Modbus
addresses: AIN# at ``2 * #`` (FLOAT32), DAC0 / DAC1 at 1000 / 1002 (FLOAT32), DIO#_EF_READ_A
at ``3000 + 2 * #`` (UINT32), DIO#_EF_ENABLE / DIO#_EF_INDEX at ``44000 + 2 * #`` /
``44100 + 2 * #``; FLOAT32 big-endian, high word first (LabJack T-Series datasheet section 3.1
"Modbus Map"; LabJack's ljm_constants, ``gen_output/LabJackMModbusMap.h``).

Faults. A request that times out, a refused or dropped connection, a Modbus exception reply:
``read()`` / ``write()`` raise ``OSError`` (a ``read_error`` / ``write_error`` fault of the
period), never a stale value as a measurement. After any failure the connection is closed,
so a reply that comes after its request timed out can never be taken for the answer to a
later one; the next call reconnects (``reconnects`` counts them). Registers of ``init`` in
the map (the LabJack's counter setup) are written on the first connection only, so a
reconnect does not reset the flowmeter counters.

Threading: the loop serialises every call (its lock); the driver has no lock of its own.
Device-side deadline: a DAQ's own watchdog (the T7's WATCHDOG registers, set once by the lab)
holds the valves at 0 V when the host stops writing; the driver cannot provide it.
"""

from __future__ import annotations

import inspect
import logging
import math
from typing import Any

from .._validate import finite_float, positive_int
from ..rig.measurement import Measurement
from ..valve_mode import ValveMode
from .clocks import MonotonicClock
from .devices import DEFAULT_Y_RANGE
from .modbus_map import INPUT_FIELDS, RegisterMap, encode_raw, load_map

__all__ = ["ModbusIO"]


def _client_class() -> Any:
    try:
        from pymodbus.client import ModbusTcpClient
    except ImportError as exc:  # pragma: no cover - the extra is absent
        raise ImportError("ModbusIO needs pymodbus (pip install 'mpc_muscle[hardware]' or "
                          "pip install pymodbus)") from exc
    # pymodbus logs every unanswered request ("No response received ..."); the driver reports
    # each as a fault itself, so without a logging configuration of the application's own
    # they went to stderr through logging's last-resort handler, in the middle of a run. A
    # NullHandler is the library's way to stay quiet unless the application configures
    # logging (its handlers still receive the records: they propagate).
    logger = logging.getLogger("pymodbus")
    if not any(isinstance(h, logging.NullHandler) for h in logger.handlers):
        logger.addHandler(logging.NullHandler())
    return ModbusTcpClient


def _unit_keyword(method: Any) -> str:
    """Return the unit-id keyword of a pymodbus client call: device_id or (older) slave."""
    params = inspect.signature(method).parameters
    for name in ("device_id", "slave", "unit"):
        if name in params:
            return name
    return "slave"


class ModbusIO:
    """The loop's I/O device over a Modbus TCP DAQ (module docs).

    Parameters
    ----------
    host : str
        The DAQ's address (e.g. ``"192.168.1.207"``).
    port : int
        TCP port (1..65535; 502 is Modbus's).
    register_map : str, path or RegisterMap
        ``"labjack-t7"`` (built in) or the path of a TOML map
        (:mod:`~mpc_muscle.realtime.modbus_map`).
    timeout : float
        Longest wait for a reply [s] (0.001..10); a request not answered by then is a fault.
        Keep it under a quarter of the period: in a faulted period the read and the 0 V write
        may each wait this long. The default 0.005 s is for a wired DAQ on a quiet local
        network at the thesis's 0.01 s period (measure the round trip of yours first); WiFi
        needs more, and a longer period.
    clock : MonotonicClock, optional
        The loop's clock (time stamps of the measurements).
    on_start : callable, optional
        Called with the loop's time origin [s] in :meth:`start` (an emulator aligns its
        clock to it; a real DAQ needs none).
    unit_id : int, optional
        The Modbus unit id (default the map's).

    Attributes
    ----------
    safe_command : float
        0.0 V.
    y_range : (float, float)
        Plausible displacement range [mm].
    reads, writes, safe_writes, reconnects, read_errors, write_errors, safe_failures : int
        Counters (diagnostics).
    """

    def __init__(self, host: str, port: int = 502, register_map: Any = "labjack-t7", *,
                 timeout: float = 0.005, clock: Any = None, on_start: Any = None,
                 unit_id: int | None = None) -> None:
        if not isinstance(host, str) or not host.strip():
            raise ValueError(f"host must be a non-empty host name or IP address, got {host!r}")
        self.host = host
        self.port = positive_int("port", port, maximum=65535)
        self.map: RegisterMap = load_map(register_map)
        self.timeout = finite_float("timeout", timeout, "s", lo=0.001, hi=10.0)
        self.unit_id = (self.map.unit_id if unit_id is None
                        else positive_int("unit_id", unit_id, minimum=0, maximum=255))
        if on_start is not None and not callable(on_start):
            raise ValueError(f"on_start must be callable or None, got {on_start!r}")
        self.on_start = on_start
        self.clock = clock if clock is not None else MonotonicClock()
        self.safe_command = 0.0
        self.y_range = DEFAULT_Y_RANGE
        self.command_range = self.map.command_range
        # the client is built (pymodbus imported: ~0.1 s) here, not in the loop's first period
        self._client: Any = _client_class()(self.host, port=self.port, timeout=self.timeout,
                                            retries=0)
        self._kw = _unit_keyword(self._client.read_holding_registers)
        self._connected = False
        self._initialised = False
        self._t0: float | None = None
        self.reads = self.writes = self.safe_writes = self.reconnects = 0
        self.read_errors = self.write_errors = self.safe_failures = 0
        #: the last error (text), for the loop's fault detail and diagnostics
        self.last_error = ""

    # -- the connection ------------------------------------------------------------------------
    def _connect(self) -> Any:
        if self._connected:
            return self._client
        if not self._client.connect():
            self._client.close()
            raise ConnectionError(f"no Modbus TCP connection to {self.host}:{self.port}")
        self._connected = True
        self.reconnects += self._initialised
        if not self._initialised:
            for address, kind, value in self.map.init:
                self._call("write_registers", address, encode_raw(kind, value,
                                                                  self.map.big_word_order))
            self._initialised = True
        return self._client

    def _drop(self, exc: BaseException) -> None:
        """Close the connection after a failure (a late reply must never answer a later request)."""
        self.last_error = f"{type(exc).__name__}: {exc}"
        self._connected = False
        try:
            self._client.close()
        except Exception:  # pragma: no cover - closing a broken socket
            pass

    def _call(self, op: str, address: int, arg: Any) -> Any:
        """One request; ``OSError`` on a timeout, a broken connection or an exception reply."""
        client = self._client
        kwargs = {self._kw: self.unit_id}
        if op == "write_registers":
            result = client.write_registers(address, list(arg), **kwargs)
        else:
            result = getattr(client, op)(address, count=arg, **kwargs)
        if result is None or (hasattr(result, "isError") and result.isError()):
            raise OSError(f"Modbus {op} at register {address} failed: {result}")
        return result

    def _request(self, op: str, address: int, arg: Any) -> Any:
        try:
            self._connect()
            return self._call(op, address, arg)
        except OSError as exc:
            self._drop(exc)
            raise
        except Exception as exc:   # pymodbus's own exceptions (ModbusException and others)
            self._drop(exc)
            raise OSError(f"Modbus {op} at register {address} to {self.host}:{self.port}: "
                          f"{type(exc).__name__}: {exc}") from exc

    # -- the device ----------------------------------------------------------------------------
    @property
    def sample_time_origin(self) -> float | None:
        """Clock time [s] at which a measurement's ``t`` is 0 (the ``start`` time), or None."""
        return self._t0

    def connect(self) -> None:
        """Open the connection and write the map's ``init`` registers now.

        ``ConnectionError`` if the DAQ cannot be reached. Optional: :meth:`start` connects
        too, but within the loop's first period (a first connection and the LabJack's counter
        setup take a few ms, which can make period 0 an overrun).
        """
        try:
            self._connect()
        except Exception as exc:
            self._drop(exc)
            raise ConnectionError(f"cannot connect ModbusIO to {self.host}:{self.port}: "
                                  f"{self.last_error}") from exc

    def start(self, t0: float) -> None:
        """Set the time origin ``t0`` [s], connect (``ConnectionError``: unreachable), write 0 V."""
        self._t0 = float(t0)
        if self.on_start is not None:
            self.on_start(self._t0)
        self.connect()
        self.safe_state()

    def read(self) -> Measurement:
        """Read every input channel; ``OSError`` (a loop fault) when any request fails."""
        sent = self.clock.now()
        fn = ("read_holding_registers" if self.map.read_function == "holding"
              else "read_input_registers")
        values = dict.fromkeys(INPUT_FIELDS, math.nan)
        try:
            for start, count, channels in self.map.input_blocks:
                regs = list(self._request(fn, start, count).registers)
                if len(regs) != count:
                    raise OSError(f"Modbus reply at register {start}: {len(regs)} registers, "
                                  f"asked for {count}")
                for ch in channels:
                    i = ch.address - start
                    values[ch.name] = self.map.decode(ch, regs[i:i + ch.count])
        except OSError as exc:
            self.read_errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            raise
        self.reads += 1
        t = sent - (self._t0 if self._t0 is not None else sent)
        return Measurement(t, **values)

    def _write_volts(self, command: float) -> None:
        values = self.map.output_values(command)
        for start, _count, channels in self.map.output_blocks:
            regs: list[int] = []
            for ch in channels:
                regs += self.map.encode(ch, values[ch.name])
            self._request("write_registers", start, regs)

    def write(self, command: Any) -> None:
        """Write the valve ``command`` [V] (within the map's range); ``OSError`` on failure."""
        if isinstance(command, ValveMode):
            raise ValueError("ModbusIO drives proportional valves: the command must be a "
                             f"voltage [V] in {list(self.command_range)}, got {command!r}")
        lo, hi = self.command_range
        u = finite_float("valve command", command, "V", lo=lo, hi=hi)
        try:
            self._write_volts(u)
        except OSError:
            self.write_errors += 1
            raise
        self.writes += 1

    def safe_state(self) -> None:
        """Write 0 V (both valves closed); never raises (a failure is counted)."""
        try:
            self._write_volts(0.0)
            self.safe_writes += 1
        except Exception as exc:
            self.safe_failures += 1
            self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self) -> None:
        """Write 0 V and close the connection."""
        if self._connected:
            self.safe_state()
        self._client.close()
        self._connected = False

    def stats(self) -> dict[str, Any]:
        """Return the counters and the last error."""
        return {"reads": self.reads, "writes": self.writes, "safe_writes": self.safe_writes,
                "reconnects": self.reconnects, "read_errors": self.read_errors,
                "write_errors": self.write_errors, "safe_failures": self.safe_failures,
                "last_error": self.last_error}
