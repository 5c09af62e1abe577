"""ModbusIO (issue 28 item 5): the loop through a Modbus TCP DAQ emulated on 127.0.0.1.

The emulator (mpc_muscle.realtime.modbus_emulator) is a Modbus TCP server written on the
specification, with the virtual rig behind the same register map; the driver is pymodbus's
client. Periods are generous (Ts 0.05 s) and nothing asserts a time: the tests run on two
loaded cores.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle.realtime import MonotonicClock, RealtimeLoop, RigIO, SimulatedClock
from mpc_muscle.realtime.modbus_emulator import ModbusEmulator
from mpc_muscle.realtime.modbus_io import ModbusIO
from mpc_muscle.realtime.modbus_map import RegisterMap, decode_raw, encode_raw, load_map
from mpc_muscle.references import thesis_sine

# the driver imports pymodbus when it is built, so the imports above work without it
pytest.importorskip("pymodbus", reason="ModbusIO needs pymodbus (the 'hardware' extra)")

Ts = 0.05


def _pi():
    return mm.PI(kp=0.65, ki=12.12, Ts=Ts)


def _loop(io, clock, reference):
    return RealtimeLoop(io, _pi(), reference, clock=clock, saturation_timeout=None,
                        stuck_samples=None)


@pytest.fixture
def emulated():
    clock = MonotonicClock()
    emu = ModbusEmulator(Ts=Ts, seed=1, clock=clock)
    io = ModbusIO("127.0.0.1", emu.port, timeout=0.02, clock=clock, on_start=emu.start)
    io.connect()                       # before the run, as a lab would (its docstring)
    yield emu, io, clock
    io.close()
    emu.close()


def _at(delay, fn):
    th = threading.Timer(delay, fn)
    th.daemon = True
    th.start()
    return th


# -- the LabJack T7 map against LabJack's documented addresses -------------------------------
# LabJack T-Series datasheet 3.1 (Modbus map) / ljm_constants gen_output/LabJackMModbusMap.h:
# AIN0 = 0, AIN1 = 2 (FLOAT32), DAC0 = 1000 (FLOAT32), DIO0_EF_READ_A = 3000,
# DIO1_EF_READ_A = 3002, DIO0/1_EF_ENABLE = 44000/44002, DIO0/1_EF_INDEX = 44100/44102 (UINT32)
def test_labjack_map_uses_the_documented_addresses():
    m = load_map("labjack-t7")
    got = {n: (c.address, c.type) for n, c in {**m.inputs, **m.outputs}.items()}
    assert got == {"displacement": (0, "float32"), "pressure": (2, "float32"),
                   "volume_in": (3000, "uint32"), "volume_out": (3002, "uint32"),
                   "command": (1000, "float32")}
    assert m.big_word_order
    assert m.unit_id == 1
    init = [(a, k, v) for a, k, v in m.init]
    assert init == [(44000, "uint32", 0), (44002, "uint32", 0), (44100, "uint32", 8),
                    (44102, "uint32", 8), (44000, "uint32", 1), (44002, "uint32", 1)]
    # the valve command -10..10 V on DAC0 0..5 V; 0 V (safe) is 2.5 V = 0x40200000
    assert m.command_range == (-10.0, 10.0)
    assert m.encode(m.outputs["command"], 0.0) == [0x4020, 0x0000]
    assert m.encode(m.outputs["command"], 10.0) == [0x40A0, 0x0000]        # 5.0 V
    assert decode_raw("uint32", [0x0001, 0x0002]) == 65538.0                # high word first
    assert encode_raw("float32", 1.0, big_word_order=False) == [0x0000, 0x3F80]


def _doc(**over):
    doc = {"channels": {
        "displacement": {"address": 0, "type": "float32", "direction": "input", "scale": 20.0},
        "command": {"address": 10, "type": "float32", "direction": "output", "scale": 4.0,
                    "offset": -10.0, "raw_min": 0.0, "raw_max": 5.0}}}
    for path, value in over.items():
        d = doc
        *keys, last = path.split("__")
        for k in keys:
            d = d.setdefault(k, {})
        if value is None:
            del d[last]
        else:
            d[last] = copy.deepcopy(value)
    return doc


@pytest.mark.parametrize(("over", "match"), [
    ({"channels__displacement": None}, "needs an input channel 'displacement'"),
    ({"channels__command": None}, "'command' alone or 'valve_in' and 'valve_out'"),
    ({"channels__displacement__type": "float64"}, "type must be one of"),
    ({"channels__displacement__adress": 3}, "unknown key 'adress'; did you mean 'address'"),
    ({"channels__displacement__address": 70000}, r"address must be an integer in \[0, 65534\]"),
    ({"channels__displacement__scale": 0.0}, "scale must not be 0"),
    ({"channels__command__raw_min": None}, "needs raw_min and raw_max"),
    ({"channels__command__offset": 5.0}, r"cannot command 0 V .* \[5, 25\]"),
    ({"channels__command__address": 1}, "both use register 1"),
    ({"channels__presure": {"address": 4, "type": "float32", "direction": "input"}},
     "did you mean 'pressure'"),
    ({"word_order": "middle"}, "word_order must be one of 'big', 'little'"),
    ({"unit_id": 300}, r"unit_id must be an integer in \[0, 255\]"),
])
def test_bad_register_maps_name_the_problem(over, match):
    with pytest.raises(ValueError, match=match):
        RegisterMap(_doc(**over), "lab.toml")


_HALVES = {"channels__command": None,
           "channels__valve_in": {"address": 10, "type": "uint16", "direction": "output",
                                  "scale": 0.001, "raw_min": 0, "raw_max": 10000},
           "channels__valve_out": {"address": 11, "type": "uint16", "direction": "output",
                                   "scale": 0.001, "raw_min": 0, "raw_max": 10000}}


@pytest.mark.parametrize(("over", "match"), [
    # a new user's trial: these were refused with a misleading message, or accepted
    ({"channels__displacement__direction": None}, r"needs a direction \('input' or 'output'\)"),
    ({"channels__command__direction": "input"}, "'command' is an output channel"),
    ({"channels__pressure": {"address": 4, "type": "float32", "direction": "output"}},
     "'pressure' is an input channel"),
    ({"channels__command__type": "uint16", "channels__command__raw_min": -5.0,
      "channels__command__offset": 0.0},
     r"raw_min \(-5\) does not fit a uint16 register"),
    ({"channels__command__type": "int16", "channels__command__raw_max": 40000.0,
      "channels__command__offset": -5.0},
     r"raw_max \(40000\) does not fit a int16 register"),
    ({**_HALVES, "channels__valve_in__scale": -0.001},
     "'valve_in' cannot open its valve: its range is"),
])
def test_register_map_mistakes_a_user_made_are_named(over, match):
    with pytest.raises(ValueError, match=match):
        RegisterMap(_doc(**over), "lab.toml")


def test_toml_map_file_and_bad_paths(tmp_path):
    good = tmp_path / "daq.toml"
    good.write_text('[channels.displacement]\naddress = 0\ntype = "int16"\ndirection = "input"\n'
                    'scale = 0.01\n[channels.valve_in]\naddress = 1\ntype = "uint16"\n'
                    'direction = "output"\nscale = 0.001\nraw_min = 0\nraw_max = 10000\n'
                    '[channels.valve_out]\naddress = 2\ntype = "uint16"\ndirection = "output"\n'
                    'scale = 0.001\nraw_min = 0\nraw_max = 10000\n')
    m = load_map(good)
    assert m.command_range == (-10.0, 10.0)
    assert m.output_values(-3.0) == {"valve_in": 0.0, "valve_out": 3.0}
    assert [(s, n) for s, n, _ in m.output_blocks] == [(1, 2)]        # one write for both
    bad = tmp_path / "bad.toml"
    bad.write_text("channels = [")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_map(bad)
    with pytest.raises(ValueError, match="neither a built-in map"):
        load_map(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match=r"register_map must be a built-in map's name \('labjack-t7'\)"):
        load_map(3)


def test_bad_arguments_name_unit_and_range(emulated):
    _emu, io, clock = emulated
    with pytest.raises(ValueError, match=r"port .*65535"):
        ModbusIO("127.0.0.1", 70000)
    with pytest.raises(ValueError, match=r"timeout must be finite and in \[0.001, 10\] \[s\]"):
        ModbusIO("127.0.0.1", timeout=0.0)
    with pytest.raises(ValueError, match="host"):
        ModbusIO("")
    io.start(clock.now())
    with pytest.raises(ValueError, match=r"valve command must be finite and in \[-10, 10\] \[V\]"):
        io.write(12.0)
    with pytest.raises(ValueError, match="proportional valves"):
        io.write(mm.ValveMode.KEEP)


# -- the closed loop -----------------------------------------------------------------------
def _tracking(run, reference, lo):
    ks = np.array([k for k, s in zip(run.k.tolist(), run.state, strict=True)
                   if s == "run" and k >= lo])
    i = np.searchsorted(run.k, ks)
    return float(np.mean(np.abs(reference(ks * Ts) - run.measured[i]))), run.measured[i]


def _replay(applied, seed=1):
    """The rig's sample at the start of each period, replaying the commands it ran with."""
    rig = mm.VirtualRig(Ts=Ts)
    out = [rig.reset(seed).displacement]
    out += [rig.step(u).displacement for u in applied]
    return np.array(out)


class _Float32Wire:
    """The in-process rig with the LabJack map's FLOAT32 rounding, written with numpy.

    AIN0 = displacement / 20 mm/V, DAC0 = (u + 10 V) / 4, each rounded to float32: what the
    Modbus path does to the two signals PI uses, independently of modbus_map's code.
    """

    def __init__(self, io):
        self.io, self.Ts, self.clock, self.y_range = io, io.Ts, io.clock, io.y_range

    def start(self, t0):
        self.io.start(t0)

    def read(self):
        m = self.io.read()
        return replace(m, displacement=float(np.float32(m.displacement / 20.0)) * 20.0)

    def write(self, u):
        self.io.write(float(np.float32((u + 10.0) / 4.0)) * 4.0 - 10.0)

    def safe_state(self):
        self.io.safe_state()


@pytest.mark.parametrize("n", [100, pytest.param(600, marks=pytest.mark.slow)])
def test_closed_loop_through_modbus_equals_the_in_process_rig(emulated, n):
    # 1. Timing-free: every sample the loop controlled on is the rig's sample of that period
    #    (a replay of the commands the emulated rig ran with), up to FLOAT32 on the wire:
    #    20 mm/V * 2^-24 * 10 V ~ 1.2e-5 mm, below the potentiometer's 0.05 mm resolution.
    # 2. Against the in-process rig (same plant, seed, PI; simulated clock) with the same
    #    FLOAT32 rounding of displacement and command: the same samples (1e-9 mm) when the
    #    Modbus run lost no period, so the tracking is equal, far inside the 0.1 mm sensor
    #    noise. Without the rounding the runs part after ~530 periods: a 1e-6 V difference in
    #    the command flips one 0.05 mm potentiometer step and PI follows it (max 1.5 mm, mean
    #    |r - y| 4.932 vs 4.920 mm over 600 periods). A period lost to the machine's load
    #    (an overrun: safe state, PI reset) is a difference of timing, not of the Modbus path;
    #    such an attempt is repeated once, then the comparison is skipped.
    emu, io, clock = emulated
    reference = thesis_sine(0.0)
    sim = SimulatedClock()
    local = _loop(_Float32Wire(RigIO(mm.VirtualRig(Ts=Ts), sim, seed=1)), sim,
                  reference).run(n)
    assert not local.fault_counts()
    e_local, y_local = _tracking(local, reference, 20)
    for attempt in range(2):
        run = _loop(io, clock, reference).run(n)
        ok = np.array([s == "run" for s in run.state])
        truth = _replay(emu.rig.applied)[run.k[ok]]
        wire = float(np.max(np.abs(run.measured[ok] - truth)))
        assert wire < 1e-4, wire
        assert io.read_errors == 0
        assert emu.rig.command == 0.0               # the run ended with 0 V on the DAQ
        e_modbus, y_modbus = _tracking(run, reference, 20)
        lost = run.fault_counts()
        dy = float("nan") if lost else float(np.max(np.abs(y_modbus - y_local)))
        print(f"attempt {attempt}: wire {wire:.2e} mm, mean |r - y| modbus {e_modbus:.4f} mm, "
              f"in process {e_local:.4f} mm, max |dy| {dy:.2e} mm, faults {lost}, "
              f"{io.stats()}")
        if not lost:
            assert dy <= 1e-9
            assert abs(e_modbus - e_local) <= 1e-9
            return
    pytest.skip(f"periods lost to the machine's load in both attempts ({lost}): the samples "
                f"through Modbus were checked exactly, the comparison is not meaningful")


def test_a_server_that_stops_answering_is_a_fault_then_recovers(emulated):
    emu, io, clock = emulated
    reference = thesis_sine(0.0)
    _at(1.5, emu.stall)
    _at(2.5, emu.resume)                            # ~20 periods without an answer
    run = _loop(io, clock, reference).run(100)
    faults = run.fault_counts()
    print(f"faults {faults}, {io.stats()}, expired periods on the rig {emu.rig.expired_periods}")
    assert faults.get("read_error", 0) >= 5, faults
    assert io.read_errors >= 5
    assert io.reconnects >= 1
    # the loop commanded 0 V in the faulted periods; the DAQ itself ran them at 0 V (its
    # watchdog), since neither the writes nor the safe state reached it
    assert all(s != "run" for s in run.state[35:45]), run.state[30:50]
    assert emu.rig.expired_periods >= 5
    assert run.state[-1] == "run"                   # recovered after the server returned
    late = [k for k, s in zip(run.k.tolist(), run.state, strict=True) if s == "run"]
    assert late[-1] == 99
    assert len([k for k in late if k > 60]) >= 30


def test_a_dropped_connection_reconnects(emulated):
    emu, io, clock = emulated
    _at(1.0, emu.drop)
    _at(1.5, emu.drop)
    run = _loop(io, clock, thesis_sine(0.0)).run(60)
    print(f"faults {run.fault_counts()}, {io.stats()}")
    assert io.reconnects >= 2
    assert sum(run.fault_counts().values()) <= 10   # a fault per drop and the recovery
    assert run.state[-1] == "run"


def test_delayed_replies_past_the_timeout_are_faults_not_late_values(emulated):
    emu, io, clock = emulated
    io.start(clock.now())
    emu.delay(0.05)                                 # > the 0.02 s timeout
    with pytest.raises(OSError, match="read_holding_registers at register 0"):
        io.read()
    emu.resume()
    time.sleep(0.1)                                 # the late reply arrives on the old socket
    m = io.read()                                   # a new connection: a fresh sample
    assert m.t >= 0.1
    assert io.reconnects >= 1
    io.safe_state()                                 # never raises, here it succeeds
    assert io.safe_failures == 0


def test_safe_state_never_raises_with_the_device_gone(emulated):
    emu, io, clock = emulated
    io.start(clock.now())
    emu.refuse()
    io.safe_state()
    with pytest.raises(OSError, match="write_registers at register 1000"):
        io.write(1.0)
    assert io.safe_failures >= 1
    assert io.write_errors == 1
    emu.resume()
    io.write(1.0)
    assert io.writes == 1


def test_start_fails_clearly_when_nothing_listens():
    emu = ModbusEmulator(Ts=Ts)
    port = emu.port
    emu.close()
    io = ModbusIO("127.0.0.1", port, timeout=0.05)
    with pytest.raises(ConnectionError, match=f"cannot connect ModbusIO to 127.0.0.1:{port}"):
        io.start(0.0)


def test_campaign_hardware_section_modbus_counts_each_kind():
    # issue 28 item 7 (Modbus part): each injected kind detected, the plant at 0 V inside
    # every window after its first period, control resumed after the last one
    from mpc_muscle.campaign.modbus_faults import KINDS, modbus_faults

    fig = modbus_faults(120)
    print(fig)
    assert fig["faults_injected"] == dict.fromkeys(KINDS, 1)
    assert fig["faults_detected"] == dict.fromkeys(KINDS, 1)
    assert fig["plant_driven_while_faulted"] == 0
    assert fig["controlled_on_old_samples"] == 0
    assert fig["recovered"]
    assert fig["device"]["reconnects"] >= 3
    with pytest.raises(ValueError, match=r"timeout must be finite and in \[0.001, 0.0125\] \[s\]"):
        modbus_faults(120, timeout=0.02)


def test_pymodbus_unanswered_request_messages_stay_off_stderr():
    # a new user's fault runs printed pymodbus's "No response received ..." on stderr for
    # every timeout the driver had already counted as a fault (logging's last resort)
    import subprocess
    import sys

    code = ("from mpc_muscle.realtime.modbus_io import ModbusIO\n"
            "io = ModbusIO('127.0.0.1', port=1)\n"
            "import logging\n"          # pymodbus's loggers: "pymodbus.logging" (3.1+), or
            "log = logging.getLogger('pymodbus.logging')\n"   # per module before
            "log.error('No response received after 0 retries, continue with next request')\n"
            "logging.basicConfig()\n"      # an application that configures logging sees them
            "log.error('configured: seen')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "No response received" not in out.stderr
    assert "configured: seen" in out.stderr
