"""Real logs in (issue item 7 and its bad-input list): project runs, plain CSV, MAT v5 / v7.3,
the replay plant, and `mpc-muscle identify` on a saved run.

Every bad input must be a ValueError whose message names the log (its path) and the column.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.io

import mpc_muscle as mm
from mpc_muscle.cli import main
from mpc_muscle.exceptions import IdentificationError
from mpc_muscle.ident import Log, load_csv, load_mat, read_log
from mpc_muscle.rig import ModelPlant, VirtualRig
from mpc_muscle.rig.replay import ReplayPlant
from mpc_muscle.sim import simulate

N = 60
TS = 0.1


class OpenLoop(mm.controllers.base.Controller):
    """Plays a fixed command sequence, whatever it measures (an identification experiment)."""

    def __init__(self, u, Ts):
        super().__init__()
        self.u, self.Ts, self.k = np.asarray(u, dtype=float), Ts, 0

    def reset(self):
        self.k = 0

    def step(self, y, r):
        self.k += 1
        return float(self.u[self.k - 1])


@pytest.fixture
def g3():
    return mm.catalog.load("thesis-g3", y_op=0.0)  # no operating point: ARX fits it exactly


@pytest.fixture
def rig_run():
    """A short PI run on the virtual rig (it records the pressure, non-numeric columns too)."""
    rig = VirtualRig(Ts=TS)
    return simulate(rig, mm.PI(0.65, 1.0, TS), 50.0, 3.0, seed=1)


def _signals(n=N):
    k = np.arange(n)
    return {"t": k * TS, "u": np.sin(0.3 * k) * 5, "l": 40 + 10 * np.cos(0.2 * k),
            "p": 0.1 + 0.05 * np.sin(0.1 * k), "q_in": np.abs(np.sin(0.05 * k))}


def _write(path, header, rows, delimiter=","):
    lines = [delimiter.join(header)] + [delimiter.join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# -- project runs -------------------------------------------------------------------------------
def test_run_save_read_log_equals_the_run_channels_exactly(tmp_path, rig_run):
    csv_p, json_p = rig_run.save(tmp_path / "trial.1")
    direct = read_log(rig_run)
    np.testing.assert_array_equal(direct.channels["command"], rig_run.command)
    np.testing.assert_array_equal(direct.channels["displacement"], rig_run.measured)
    np.testing.assert_array_equal(direct.channels["pressure"], rig_run.pressure)
    np.testing.assert_array_equal(direct.channels["reference"], rig_run.reference)
    for src in (csv_p, json_p, tmp_path / "trial.1", str(csv_p)):
        log = read_log(src)
        assert log.source == str(csv_p)
        assert log.Ts == rig_run.Ts == 0.1
        np.testing.assert_array_equal(log.t, rig_run.t)
        assert sorted(log.channels) == ["command", "displacement", "pressure", "reference"]
        for name, a in direct.channels.items():
            np.testing.assert_array_equal(log.channels[name], a)
        assert log.units == {"command": "V", "displacement": "mm", "pressure": "MPa",
                             "reference": "mm"}
        assert log.meta == direct.meta == {"load_kg": 0.0, "valves": "proportional",
                                           "supply_pressure": rig_run.config["plant"][
                                               "supply_pressure"], "mode": "valve",
                                           "flowmeters": rig_run.config["plant"]["flowmeters"]}
        assert log.columns["displacement"] == "measured [mm]"


def test_run_without_pressure_sensor_leaves_the_channel_out(tmp_path, g3):
    run = simulate(ModelPlant(g3), mm.PI(0.1, 0.1, 0.1), 20.0, 2.0)
    csv_p, _ = run.save(tmp_path / "g3")
    head = next(h for h in csv_p.read_text().splitlines() if not h.startswith("#"))
    assert "pressure [MPa]" in head                                   # a column of NaN
    assert "pressure" not in read_log(csv_p).channels
    assert "pressure" not in read_log(run).channels


def test_run_csv_without_its_json_is_a_plain_log_and_a_foreign_json_is_refused(tmp_path,
                                                                             rig_run):
    csv_p, json_p = rig_run.save(tmp_path / "a")
    json_p.unlink()
    log = read_log(csv_p)     # the CSV's own header (# load_kg = ...) still gives the settings
    assert log.meta == read_log(rig_run).meta
    assert log.meta["load_kg"] == 0.0
    assert log.Ts == 0.1
    csv_b, _json_b = rig_run.save(tmp_path / "b")
    csv_b.write_text(csv_b.read_text().replace("50.0", "51.0"))
    with pytest.raises(ValueError, match=re.escape(str(csv_b)) + ".*not the CSV b.json"):
        read_log(csv_b)


# -- plain CSV ----------------------------------------------------------------------------------
def test_csv_with_ms_time_semicolons_and_kpa(tmp_path):
    s = _signals()
    rows = [[f"{1000 * t:g}", u, l, 1000 * p, "SUPPLY"]
            for t, u, l, p in zip(s["t"], s["u"], s["l"], s["p"], strict=True)]
    f = _write(tmp_path / "rig.csv", ["t [ms]", "u [V]", "l [mm]", "p [kPa]", "mode"], rows,
               ";")
    log = read_log(f)
    assert log.Ts == pytest.approx(0.1, rel=1e-12)            # not 100 s
    np.testing.assert_allclose(log.t, s["t"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(log.channels["pressure"], s["p"], rtol=1e-12)
    np.testing.assert_array_equal(log.channels["command"], s["u"])
    assert log.units["pressure"] == "MPa"
    assert log.columns["t"] == "t [ms]"
    d = load_csv(f)
    assert d.Ts == pytest.approx(0.1)
    assert d.input_name == "u"
    assert d.output_name == "l"
    np.testing.assert_allclose(d.t, s["t"], atol=1e-12)


@pytest.mark.parametrize("delimiter", [",", ";", "\t", "|", " "])
def test_delimiter_is_detected(tmp_path, delimiter):
    s = _signals(10)
    rows = [[t, u, l] for t, u, l in zip(s["t"], s["u"], s["l"], strict=True)]
    f = _write(tmp_path / "d.txt", ["t (s)", "u (V)", "l (mm)"], rows, delimiter)
    log = read_log(f)
    np.testing.assert_array_equal(log.channels["displacement"], s["l"])
    assert log.Ts == 0.1


def test_decimal_comma_and_numpy_savetxt_comment_header(tmp_path):
    f = tmp_path / "de.csv"
    f.write_text("t [s];u [V];l [mm]\n0,0;1,5;2\n0,1;2,5;3\n0,2;3;4\n")
    log = read_log(f)
    np.testing.assert_array_equal(log.channels["command"], [1.5, 2.5, 3.0])
    g = tmp_path / "np.csv"
    np.savetxt(g, np.column_stack([np.arange(5) * 0.01, np.ones(5), np.arange(5.0)]),
               delimiter=",", header="t [s],u [V],l [mm]")          # '# t [s],...'
    log = read_log(g)
    assert log.Ts == 0.01
    assert log.columns["command"] == "u [V]"


@pytest.mark.parametrize(("header", "factor", "channel"), [
    ("l [m]", 1e3, "displacement"), ("l [cm]", 10.0, "displacement"),
    ("l [um]", 1e-3, "displacement"), ("l [µm]", 1e-3, "displacement"),
    ("p [bar]", 0.1, "pressure"), ("p [Pa]", 1e-6, "pressure"), ("p [kPa]", 1e-3, "pressure"),
    ("p [psi]", 0.006894757293168361, "pressure"), ("p [MPa]", 1.0, "pressure"),
    ("q_in [L/min]", 1.0, "flow_in"), ("q_in [mL/s]", 0.06, "flow_in"),
    ("fm2 [m^3/s]", 6e4, "flow_out"), ("flow_out [l/min]", 1.0, "flow_out"),
    ("u [mV]", 1e-3, "command"), ("voltage [V]", 1.0, "command"),
    ("u [kPa]", 1e-3, "command"),               # a pressure-input (chapter 4) command
    ("r [mm]", 1.0, "reference"), ("y", 1.0, "displacement"),
])
def test_units_are_converted_to_the_canonical_ones(tmp_path, header, factor, channel):
    x = np.array([1.0, 2.0, 4.0, 8.0])
    f = _write(tmp_path / "u.csv", ["t [s]", header], [[0.1 * k, v] for k, v in enumerate(x)])
    log = read_log(f)
    np.testing.assert_allclose(log.channels[channel], x * factor, rtol=1e-15)


@pytest.mark.parametrize(("header", "Ts"), [("t [us]", 1e-7), ("t [min]", 6.0), ("time [s]", 0.1),
                                        ("time (ms)", 1e-4)])
def test_time_units(tmp_path, header, Ts):
    f = _write(tmp_path / "t.csv", [header, "u"], [[0.1 * k, 1.0] for k in range(5)])
    assert read_log(f).Ts == pytest.approx(Ts, rel=1e-12)


def test_channels_override_units_and_missing_time(tmp_path):
    f = _write(tmp_path / "o.csv", ["valve", "pos", "u"],
               [[k, 2.0 * k, -1.0] for k in range(6)])
    log = read_log(f, channels={"command": "valve", "displacement": "POS"}, Ts=0.01,
                   units={"pos": "cm"})
    assert log.Ts == 0.01
    assert log.columns["command"] == "valve"
    np.testing.assert_array_equal(log.channels["displacement"], 20.0 * np.arange(6))
    np.testing.assert_array_equal(log.t, np.arange(6) * 0.01)
    assert "command" in read_log(f, Ts=0.1).channels                   # 'u' by default
    assert "command" not in read_log(f, channels={"command": None}, Ts=0.1).channels


# -- MAT files ----------------------------------------------------------------------------------
def test_mat_v5_variables_struct_and_dspace(tmp_path):
    s = _signals()
    f = tmp_path / "vars.mat"
    scipy.io.savemat(f, {"t": s["t"], "u": s["u"][None, :], "l": s["l"][:, None],
                         "matrix": np.ones((3, N)), "note": "rig 2"})
    log = load_mat(f)
    assert log.Ts == 0.1
    assert sorted(log.channels) == ["command", "displacement"]
    np.testing.assert_array_equal(log.channels["displacement"], s["l"])
    g = tmp_path / "struct.mat"
    scipy.io.savemat(g, {"rec": {"time": s["t"] * 1e3, "p": s["p"] * 1e3, "u": s["u"]}})
    log = load_mat(g, units={"time": "ms", "p": "kPa"}, channels={"displacement": None})
    np.testing.assert_allclose(log.channels["pressure"], s["p"], rtol=1e-12)
    Y = np.zeros((1, 3), dtype=[("Name", "O"), ("Data", "O"), ("Unit", "O")])
    Y[0, 0] = ("Model Root/Valve/u_cmd", s["u"][None, :], "V")
    Y[0, 1] = ("Model Root/Sensors/Potentiometer [m]", s["l"][None, :] / 1e3, "")
    Y[0, 2] = ("Model Root/Sensors/p", s["p"][None, :] * 10, "bar")
    h = tmp_path / "dspace.mat"
    scipy.io.savemat(h, {"rec": {"X": {"Name": "Time", "Data": s["t"][None, :]}, "Y": Y}})
    log = load_mat(h, channels={"command": "u_cmd", "displacement": "Potentiometer"})
    np.testing.assert_allclose(log.channels["displacement"], s["l"], rtol=1e-12)
    np.testing.assert_allclose(log.channels["pressure"], s["p"], rtol=1e-12)
    assert log.columns["pressure"] == "Model Root/Sensors/p"
    assert read_log(h, channels={"command": "Model Root/Valve/u_cmd",
                                 "displacement": "Potentiometer"}).Ts == 0.1


def _mat73(path, variables):
    """Write ``variables`` as MATLAB writes a v7.3 MAT file: HDF5 after a 512-byte user block,
    arrays transposed, ``MATLAB_class`` attributes, struct arrays as references into #refs#."""
    h5py = pytest.importorskip("h5py")

    def attr(obj, cls):
        obj.attrs["MATLAB_class"] = np.bytes_(cls)

    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")

        def put(group, name, value):
            if isinstance(value, str) and not value:              # MATLAB writes an empty array as its dimensions
                ds = group.create_dataset(name, data=np.array([0, 0], dtype=np.uint64))
                attr(ds, "char")
                ds.attrs["MATLAB_empty"] = np.uint8(1)
            elif isinstance(value, str):  # 1 x n char, stored n x 1 uint16
                attr(group.create_dataset(name, data=np.array([[ord(c)] for c in value],
                                                              dtype=np.uint16)), "char")
            elif isinstance(value, dict):
                g = group.create_group(name)
                attr(g, "struct")
                for k, v in value.items():
                    put(g, k, v)
            elif isinstance(value, list):  # 1 x n struct array: per field, n references
                g = group.create_group(name)
                attr(g, "struct")
                for k in value[0]:
                    r = []
                    for i, el in enumerate(value):
                        put(refs, f"{name}{k}{i}", el[k])
                        r.append(refs[f"{name}{k}{i}"].ref)
                    g.create_dataset(k, data=np.array(r, dtype=h5py.ref_dtype).reshape(-1, 1))
            else:
                attr(group.create_dataset(name, data=np.asarray(value, dtype=float).T), "double")

        for k, v in variables.items():
            put(f, k, v)
    head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 " \
           b"schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(head.ljust(116) + bytes(8) + b"\x00\x02IM")


def test_mat_v73_variables_and_dspace(tmp_path):
    s = _signals()
    f = tmp_path / "v73.mat"
    # MATLAB N x 1 (column) stored 1 x N, 1 x N (row) stored N x 1: both must read as vectors
    _mat73(f, {"t": s["t"][:, None], "u": s["u"][None, :], "l": s["l"][:, None], "Ts": 0.1})
    with open(f, "rb") as fh:
        assert fh.read(10) == b"MATLAB 7.3"
    with pytest.raises(NotImplementedError):
        scipy.io.loadmat(f)                         # scipy refuses v7.3: h5py must read it
    log = load_mat(f)
    np.testing.assert_array_equal(log.channels["command"], s["u"])
    np.testing.assert_array_equal(log.channels["displacement"], s["l"])
    assert log.Ts == 0.1
    g = tmp_path / "dspace73.mat"
    Y = [{"Name": "Model Root/u", "Data": s["u"][None, :], "Unit": "V"},
         {"Name": "Model Root/Pressure sensor/p [kPa]", "Data": s["p"][None, :] * 1e3,
          "Unit": ""},
         {"Name": "Model Root/FM1", "Data": s["q_in"][None, :], "Unit": "L/min"}]
    _mat73(g, {"rec": {"X": {"Name": "Time", "Data": s["t"][None, :]}, "Y": Y}})
    log = read_log(g, channels={"displacement": None})
    np.testing.assert_allclose(log.channels["pressure"], s["p"], rtol=1e-12)
    np.testing.assert_array_equal(log.channels["flow_in"], s["q_in"])
    assert log.columns["pressure"] == "Model Root/Pressure sensor/p [kPa]"


# -- bad input: a ValueError naming the log and the column --------------------------------------
def _good_rows(n=10):
    return [[f"{0.1 * k:.1f}", f"{np.sin(k):.4f}", f"{k * 1.5:.2f}"] for k in range(n)]


def _bad(rows_edit=None, header=("t [s]", "u [V]", "l [mm]")):
    rows = _good_rows()
    if rows_edit:
        rows_edit(rows)
    return list(header), rows


def _gap(rows):
    del rows[4]


def _jitter(rows):
    rows[6][0] = "0.63"


def _nan(rows):
    rows[3][2] = "nan"


def _empty(rows):
    rows[5][2] = ""


def _text(rows):
    rows[2][1] = "open"


def _t_nan(rows):
    rows[7][0] = "nan"


BAD = [
    # (name, header/rows, read_log kwargs, column named, what the message says)
    ("gap", _bad(_gap), {}, "t [s]", r"gap \(1 missing sample"),
    ("non-uniform", _bad(_jitter), {}, "t [s]", "non-uniform time"),
    ("NaN", _bad(_nan), {}, "l [mm]", "not finite at line 5"),
    ("empty cell", _bad(_empty), {}, "l [mm]", "empty or not finite at line 7"),
    ("text in a channel", _bad(_text), {}, "u [V]", "not numeric \\(line 4: 'open'\\)"),
    ("NaN time", _bad(_t_nan), {}, "t [s]", "not finite at line 9"),
    ("unknown unit", _bad(header=("t [s]", "u [V]", "l [furlong]")), {}, "l [furlong]",
     "unknown unit 'furlong'"),
    ("time unit", _bad(header=("t [kg]", "u [V]", "l [mm]")), {}, "t [kg]", "unknown unit"),
    ("missing column", _bad(), {"channels": {"pressure": "p"}}, "'p'", "no column"),
    ("no time column", _bad(header=("k", "u [V]", "l [mm]")), {}, "t, time", "give Ts="),
    ("Ts disagrees", _bad(), {"Ts": 0.2}, "t [s]", "disagrees"),
    ("unknown channel", _bad(), {"channels": {"force": "u"}}, "force", "unknown channel"),
]


@pytest.mark.parametrize(("name", "table", "kwargs", "column", "what"), BAD, ids=[b[0] for b in BAD])
def test_bad_logs_raise_value_errors_naming_log_and_column(tmp_path, name, table, kwargs,
                                                           column, what):
    f = _write(tmp_path / "bad.csv", *table)
    with pytest.raises(ValueError, match=what) as exc:
        read_log(f, **kwargs)
    msg = str(exc.value)
    assert str(f) in msg, msg
    assert column in msg, msg
    assert isinstance(exc.value, IdentificationError)


def test_too_short_logs(tmp_path, g3):
    f = _write(tmp_path / "short.csv", ["t [s]", "u [V]", "l [mm]"], [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match=re.escape(str(f)) + ".*at least 2 samples"):
        read_log(f)
    g = _write(tmp_path / "short2.csv", ["t [s]", "u [V]", "l [mm]"], _good_rows(6))
    log = read_log(g)
    with pytest.raises(ValueError, match=re.escape(str(g)) + ".*too short for ARX"):
        log.require(20, "ARX(2, 1, 1)")
    assert main(["identify", str(g), "--na", "3", "--nb", "2", "--out", str(tmp_path)]) == 2


def test_too_short_for_the_orders_names_the_log_on_the_command_line(tmp_path, capsys):
    g = _write(tmp_path / "short.csv", ["t [s]", "u [V]", "l [mm]"], _good_rows(8))
    assert main(["identify", str(g), "--na", "3", "--nb", "2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err      # the error alone: no 'records no load' warning first
    assert str(g) in err
    assert "u -> l" in err
    assert "too few samples" in err


def test_bad_mat_files_name_the_file_and_variable(tmp_path):
    s = _signals()
    l = s["l"].copy()
    l[7] = np.nan
    f = tmp_path / "nan.mat"
    scipy.io.savemat(f, {"t": s["t"], "u": s["u"], "l": l})
    with pytest.raises(ValueError, match=re.escape(str(f)) + ".*'l'.*not finite at sample 7"):
        load_mat(f)
    g = tmp_path / "len.mat"
    scipy.io.savemat(g, {"t": s["t"], "u": s["u"][:20], "l": s["l"]})
    with pytest.raises(ValueError, match=re.escape(str(g)) + ".*'u' has 20 samples, the log 60"):
        load_mat(g)
    h = tmp_path / "junk.mat"
    h.write_bytes(b"not a mat file at all" * 20)
    with pytest.raises(ValueError, match=re.escape(str(h))):
        load_mat(h)
    with pytest.raises(ValueError, match="no such file"):
        load_mat(tmp_path / "missing.mat")


def test_log_rejects_partial_nan_but_keeps_an_unmeasured_channel():
    t = np.arange(5) * 0.1
    log = Log(t=t, Ts=0.1, channels={"pressure": np.full(5, np.nan)}, source="x")
    with pytest.raises(ValueError, match="'pressure'"):
        log.channel("pressure")
    with pytest.raises(ValueError, match=r"'x'.*'pressure' is not finite at sample 2"):
        Log(t=t, Ts=0.1, channels={"pressure": [0.0, 1.0, np.inf, 1.0, 1.0]}, source="x")


# -- identification from logs ---------------------------------------------------------------------
def test_identify_on_a_saved_run_csv_end_to_end(tmp_path, g3, capsys):
    u = mm.prbs(400, bit_period=5, seed=0, levels=(-5.0, 5.0))
    run = simulate(ModelPlant(g3), OpenLoop(u, g3.Ts), 0.0, u.size * g3.Ts)
    csv_p, _ = run.save(tmp_path / "prbs")
    d = load_csv(csv_p)
    assert (d.input_name, d.output_name, d.input_unit, d.output_unit) == ("command", "measured",
                                                                          "V", "mm")
    np.testing.assert_array_equal(d.u, run.command)
    out = tmp_path / "out"
    assert main(["identify", str(csv_p), "--out", str(out), "--name", "from-run",
                 "--load-kg", "0"]) == 0
    assert "command [V] -> measured [mm]" in capsys.readouterr().out
    models = mm.catalog.load_file(out / "from-run.toml")
    np.testing.assert_allclose(models["from-run"].theta, g3.theta, atol=1e-9)


def test_identify_reads_ms_time_and_semicolons(tmp_path, g3, capsys):
    u = mm.prbs(300, bit_period=4, seed=3, levels=(-4.0, 4.0))
    y = g3.simulate(u)
    rows = [[f"{100 * k}", repr(float(a)), repr(float(b)), "KEEP"] for k, (a, b) in enumerate(zip(u, y, strict=True))]
    f = _write(tmp_path / "ms.csv", ["t [ms]", "u [V]", "l [mm]", "mode"], rows, ";")
    out = tmp_path / "o"
    assert main(["identify", str(f), "--out", str(out), "--name", "ms", "--load-kg", "0"]) == 0
    assert "Ts = 0.1 s" in capsys.readouterr().out
    assert mm.catalog.load_file(out / "ms.toml")["ms"].Ts == 0.1


# -- replay -------------------------------------------------------------------------------------
def test_replay_plant_plays_a_run_back_open_loop(tmp_path, rig_run):
    csv_p, _ = rig_run.save(tmp_path / "r")
    plant = ReplayPlant(csv_p)
    assert plant.Ts == 0.1
    assert len(plant) == rig_run.t.size
    assert plant.load_kg == 0.0
    replay = simulate(plant, mm.PI(0.65, 1.0, 0.1), 50.0, plant.duration)
    np.testing.assert_array_equal(replay.measured, rig_run.measured[:-1])
    np.testing.assert_array_equal(replay.pressure, rig_run.pressure[:-1])
    np.testing.assert_array_equal(replay.command, rig_run.command[:-1])  # same loop, same data
    np.testing.assert_array_equal(plant.command_residual(), np.zeros(rig_run.t.size - 1))
    assert replay.config["plant"]["type"] == "ReplayPlant"
    assert replay.config["plant"]["valves"] == "proportional"
    with pytest.raises(ValueError, match=re.escape(str(csv_p)) + ".*past its end"):
        plant.step(0.0)
    with pytest.raises(ValueError, match="past its end"):
        simulate(ReplayPlant(rig_run), mm.PI(0.65, 1.0, 0.1), 50.0, plant.duration + 0.1)


def test_replay_plant_returns_every_logged_reading(tmp_path):
    s = _signals(8)
    f = tmp_path / "m.mat"
    scipy.io.savemat(f, {"t": s["t"], "u": s["u"], "l": s["l"], "p": s["p"], "q_in": s["q_in"]})
    plant = ReplayPlant(f)
    m0 = plant.reset()
    assert (m0.t, m0.displacement, m0.pressure, m0.flow_in) == (0.0, s["l"][0], s["p"][0],
                                                                 s["q_in"][0])
    assert np.isnan(m0.flow_out)
    m1 = plant.step(mm.ValveMode.SUPPLY if hasattr(mm, "ValveMode") else 10.0)
    assert m1.displacement == s["l"][1]
    assert m1.t == pytest.approx(0.1)
    assert plant.commands[0] == 10.0
    assert plant.command_residual()[0] == pytest.approx(10.0 - s["u"][0])
    with pytest.raises(ValueError, match="finite"):
        plant.step(np.nan)
    no_l = tmp_path / "nol.mat"
    scipy.io.savemat(no_l, {"t": s["t"], "u": s["u"]})
    with pytest.raises(ValueError, match=re.escape(str(no_l)) + ".*no channel 'displacement'"):
        ReplayPlant(no_l)
