"""``compare``'s report.html: self-contained, complete, written as a unit, loads in a browser.

The browser test renders the page in headless Chromium (Debian's ``chromium`` package) and
skips with the reason when no Chromium is installed.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import warnings
from html import escape
from html.parser import HTMLParser

import numpy as np
import pytest

import mpc_muscle as mm
from mpc_muscle import report as rp
from mpc_muscle.experiments import CONFIGURATIONS, compare
from mpc_muscle.sim import versions

DURATION = 6.0
PNG = b"\x89PNG\r\n\x1a\n"


class _Page(HTMLParser):
    """Tags with their attributes, and the text of every table cell by table id."""

    def __init__(self):
        super().__init__()
        self.tags, self.tables, self._table, self._cell = [], {}, None, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    with warnings.catch_warnings():   # the On/Off models' ReachWarning under load
        warnings.simplefilter("ignore")
        res = compare(DURATION, out, seed=3)
    return out, res


def _page(out):
    p = _Page()
    p.feed((out / "report.html").read_text(encoding="utf-8"))
    return p


def _data(table):
    """The rows of a table without its group headers (one cell spanning the row)."""
    return [r for r in table if len(r) > 1]


def test_report_is_self_contained(compared):
    out, res = compared
    assert out / "report.html" in res.files
    assert res.files[-1] == out / "report.html"
    text = (out / "report.html").read_text(encoding="utf-8")
    page = _page(out)
    tags = {t for t, _ in page.tags}
    assert "script" not in tags
    assert "link" not in tags
    assert "iframe" not in tags
    imgs = [a for t, a in page.tags if t == "img"]
    assert imgs
    for a in imgs:
        src = a["src"]
        assert src.startswith("data:image/png;base64,")
        assert a.get("alt")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == PNG
    for _, a in page.tags:
        for key in ("src", "href"):
            assert not re.match(r"^(https?:)?//", a.get(key, "")), a
    assert "default-src 'none'" in text
    assert "url(" not in text
    assert "@import" not in text


def test_report_holds_the_table_best_figures_settings_and_versions(compared):
    out, res = compared
    page = _page(out)
    head, *rows = _data(page.tables["results-table"])
    assert head[:3] == ["controller", "load [kg]", "Ts [s]"]
    assert all(re.search(r"\[(mm|s|ms|-)\]$", h) for h in head[3:]), head
    assert len(rows) == 2 * len(CONFIGURATIONS)
    ts = {r[0]: float(r[2]) for r in rows}
    assert ts["PI"] == ts["MPC-1pt"] == ts["PI-retuned"] == 0.01
    assert ts["MPC"] == ts["AMPC"] == ts["OnOff-pred"] == ts["PI-Ts0.1"] == 0.1
    mean_ampc = float(next(r for r in rows if r[0] == "AMPC" and r[1] == "0")[3])
    assert mean_ampc == pytest.approx(res.to_dict()["AMPC"]["0"]["mean_abs_error"], abs=5e-3)
    text = (out / "report.html").read_text(encoding="utf-8")
    defs = re.search(r'<dl id="definitions">(.*?)</dl>', text, re.S).group(1)
    for h in head:                                   # every column is defined
        assert f"<dt>{escape(h)}</dt>" in defs, h
    best = page.tables["best-table"]
    assert best[0] == ["metric", "load 0 kg, Ts 0.1 s", "load 0 kg, Ts 0.01 s",
                       "load 3.5 kg, Ts 0.1 s", "load 3.5 kg, Ts 0.01 s"]
    assert len(best) == 1 + 7
    for load in ("0", "3.5"):                        # best = lowest of its load and Ts
        for Ts in ("0.1", "0.01"):
            lowest = min((r for r in res.rows if f"{r['load_kg']:g}" == load
                          and f"{r['Ts']:g}" == Ts), key=lambda r: r["rms_error"])
            col = best[0].index(f"load {load} kg, Ts {Ts} s")
            assert best[3][col].startswith(lowest["controller"])
    # an error panel figure per load, a valve-mode strip per load, tracking overview per load
    alts = [a["alt"] for t, a in page.tags if t == "img"]
    for load in ("0", "3.5"):
        assert f"tracking error per controller, load {load} kg" in alts
        assert f"valve modes of the On/Off controllers, load {load} kg" in alts
    settings = dict(r for r in page.tables["run-settings"])
    assert settings["duration [s]"] == "6"
    assert settings["seed"] == "3"
    assert settings["loads [kg]"] == "0, 3.5"
    conf = page.tables["configurations"]
    assert {r[0] for r in conf[1:]} == set(CONFIGURATIONS)
    assert any("Hp = 5" in r[5] for r in conf[1:])
    assert dict(page.tables["versions"]) == versions()


def test_report_records_the_tables_it_was_written_with(compared):
    out, _ = compared
    assert rp.check_report(out) == {"compare.csv": True, "compare.json": True}
    tmp = out.parent / "mismatch"
    shutil.copytree(out, tmp)
    (tmp / "compare.csv").write_text("controller\n")
    assert rp.check_report(tmp) == {"compare.csv": False, "compare.json": True}


def test_a_failing_report_writes_nothing(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("report failed")

    monkeypatch.setattr(rp, "build_report", boom)
    with pytest.raises(RuntimeError, match="report failed"):
        compare(1.0, tmp_path / "out", loads=(0.0,), controllers=["PI"])
    assert not (tmp_path / "out").exists()


def test_report_without_figures_still_has_tables(tmp_path):
    res = compare(1.0, tmp_path, loads=(0.0,), controllers=["PI", "OnOff-relay"],
                  figures=False)
    page = _page(tmp_path)
    assert not [t for t, _ in page.tags if t == "img"]
    assert len(_data(page.tables["results-table"])) == 3
    assert not list(tmp_path.glob("*.png"))
    assert tmp_path / "report.html" in res.files
    assert compare(1.0, tmp_path / "no", loads=(0.0,), controllers=["PI"],
                   report=False).files
    assert not (tmp_path / "no" / "report.html").exists()


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    pytest.skip("no Chromium to render report.html headless (Debian: apt-get install "
                "chromium); the static checks above still ran")


def _browser(exe, tmp_path, *args):
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--no-first-run", "--disable-extensions", f"--user-data-dir={tmp_path / 'profile'}",
           *args]
    env = {**os.environ, "HOME": str(tmp_path)}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)


#: appended to a copy of the page (its policy extended by inline scripts only): after load,
#: the count of images and those that did not decode, and the tables, as a body attribute
_CHECK = """<script>window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  document.body.setAttribute('data-check', JSON.stringify({images: imgs.length,
    broken: bad.map(function (i) { return i.alt; }),
    data: imgs.every(function (i) { return i.src.indexOf('data:image/png;base64,') === 0; }),
    rows: document.querySelectorAll('#results-table tbody tr:not(.group)').length,
    groups: document.querySelectorAll('#results-table tr.group').length,
    caption: document.querySelector('#results-table caption').textContent,
    wrapped: Array.prototype.slice.call(document.querySelectorAll('#warnings-table td'))
      .every(function (c) { return c.scrollWidth <= c.clientWidth + 1; }),
    overflow: document.querySelector('#warnings-table').getBoundingClientRect().right
      - document.documentElement.clientWidth,
    width: imgs.map(function (i) { return i.naturalWidth; })}));
});</script>"""


def test_report_renders_in_headless_chromium(compared, tmp_path):
    exe = _chromium()
    out, _ = compared
    text = (out / "report.html").read_text(encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("default-src 'none';", "default-src 'none'; script-src "
                                  "'unsafe-inline';").replace("</body>", _CHECK + "</body>"),
                     encoding="utf-8")
    res = _browser(exe, tmp_path, "--virtual-time-budget=10000", "--window-size=1400,3000",
                   "--dump-dom", probe.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    assert 'id="results-table"' in res.stdout
    assert "Column definitions" in res.stdout
    m = re.search(r"data-check=\"([^\"]*)\"", res.stdout)
    assert m, "the inline check did not run: " + res.stdout[:500]
    check = json.loads(m.group(1).replace("&quot;", '"'))
    assert check["images"] >= 6, check
    assert check["broken"] == [], check
    assert check["data"], check
    assert check["rows"] == 2 * len(CONFIGURATIONS)
    assert min(check["width"]) > 100
    # a header row per load and Ts, the reason in the table's caption; the long warnings
    # wrap inside their cells and the table ends inside the window
    assert check["groups"] == 4
    assert "not ranked against each other" in check["caption"]
    assert check["wrapped"], check
    assert check["overflow"] <= 0, check
    # the page itself (policy intact, no script): a screenshot that is not blank
    shot = tmp_path / "report.png"
    res = _browser(exe, tmp_path, f"--screenshot={shot}", "--window-size=1400,3000",
                   (out / "report.html").as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    assert shot.exists(), res.stderr[-2000:]
    from matplotlib.image import imread

    img = np.asarray(imread(shot))[..., :3]
    assert img.shape[:2] == (3000, 1400)
    ink = np.mean(img.min(axis=2) < 0.9)         # share of pixels that are not near-white
    assert 0.03 < ink < 0.9, ink
    assert img.std() > 0.05


def _row(name, load, mean, supply, switches, median):
    return {"controller": name, "label": name, "load_kg": load, "Ts": 0.1,
            "mean_abs_error": mean, "max_abs_error": 2 * mean, "rms_error": 1.2 * mean,
            "supply_time": supply, "switches": switches, "step_time_median": median,
            "step_time_p99": 2 * median}


def test_best_is_judged_at_the_displayed_precision_and_valves_need_a_small_error():
    rows = [_row("PI", 0.0, 1.08, 2.4, 6, 1.6475e-6),       # 0.002 ms both, 1 ns apart
            _row("PI-retuned", 0.0, 1.50, 2.1, 4, 1.6485e-6),
            _row("AMPC", 0.0, 0.41, 2.2, 2, 4.9e-5),
            _row("OnOff-pred", 0.0, 2.24, 0.8, 19, 1.7e-5),  # 5x the best error
            _row("lazy", 0.0, 30.0, 0.0, 0, 1e-5)]           # no water, no switches, no tracking
    best = rp.best_per_load(rows)["0"]
    assert best["step_time_median"][0] == ["PI", "PI-retuned"]
    assert best["step_time_median"][1] == pytest.approx(1.6475e-6)
    # Supply time / switches only among mean |e| <= 2 x 0.41 mm: AMPC alone
    assert best["supply_time"] == (["AMPC"], 2.2)
    assert best["switches"] == (["AMPC"], 2)
    rows[1]["mean_abs_error"] = 0.82                            # exactly 2x: admitted
    best = rp.best_per_load(rows)["0"]
    assert best["supply_time"] == (["PI-retuned"], 2.1)
    assert best["switches"][0] == ["AMPC"]
    assert rp.best_per_load([_row("a", 0.0, 1.004, 1, 1, 1e-6), _row("b", 0.0, 0.996, 1, 1,
                                                                     1e-6)])["0"][
        "mean_abs_error"][0] == ["a", "b"]                       # both show 1.00 mm


def test_best_table_rule_units_and_green_cells(compared):
    out, res = compared
    page = _page(out)
    best = {r[0]: r[1:] for r in page.tables["best-table"][1:]}
    assert "switches" in best
    assert "switches [-]" not in best
    assert not any(c.endswith(" -)") for c in best["switches"]), best["switches"]
    text = (out / "report.html").read_text(encoding="utf-8")
    assert "within 2x of the group&#x27;s best mean |e|" in text
    for load in (0.0, 3.5):
        for Ts in (0.1, 0.01):
            sel = [r for r in res.rows if r["load_kg"] == load and r["Ts"] == Ts]
            good = 2 * min(r["mean_abs_error"] for r in sel)
            crowned = rp.best_per_group(sel)[(f"{load:g}", f"{Ts:g}")]["switches"][0]
            assert all(r["mean_abs_error"] <= good for r in sel if r["controller"] in crowned)
            pool = ", ".join(r["controller"] for r in sel if r["mean_abs_error"] <= good)
            assert f"load {load:g} kg, Ts {Ts:g} s: {pool}" in text.split(
                "Ranked for Supply time")[1][:600]


def test_report_lists_the_runs_warnings_and_comparison_returns_them(compared):
    out, res = compared
    assert any(w.startswith("OnOff-pred, load 3.5 kg: ReachWarning: reference")
               and "model thesis-g4 " in w for w in res.warnings), res.warnings
    assert len(res.warnings) == len(res.warning_records) >= 1
    rows = _page(out).tables["warnings-table"]
    assert rows[0] == ["configuration", "load [kg]", "expected?", "warning"]
    assert ["OnOff-pred", "3.5"] in [r[:2] for r in rows[1:]]
    assert all(r[3].startswith("ReachWarning: reference ") for r in rows[1:])
    assert 'href="#warnings"' in (out / "report.html").read_text(encoding="utf-8")


def test_compare_emits_each_warning_once_at_its_caller():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # the printed Table 5.3 hybrid (the configuration predicts with the twin's): its reach
        # about 95 mm misses the loaded sine
        bw = mm.configs.resolve("OnOff-pred-BW", model="thesis-g4-bw")
        res = compare(4.0, None, loads=(3.5,), controllers=[bw])
    reach = [w for w in caught if "leaves the reach" in str(w.message)]
    assert len(reach) == 1, ([
        (w.filename, str(w.message)) for w in caught])
    assert reach[0].filename == __file__, ([
        (w.filename, str(w.message)) for w in caught])
    said = str(reach[0].message)
    assert said.startswith("OnOff-pred-BW, load 3.5 kg: ")
    assert "model thesis-g4-bw " in said
    assert res.warnings == [said.replace("OnOff-pred-BW, load 3.5 kg: ",
                                         "OnOff-pred-BW, load 3.5 kg: ReachWarning: ", 1)]


def test_report_context_note_configurations_and_versions(compared):
    out, _ = compared
    text = (out / "report.html").read_text(encoding="utf-8")
    note = re.search(r'<ul id="read-first">(.*?)</ul>', text, re.S).group(1)
    assert "PI, PI-retuned, MPC-1pt are sampled at Ts = 0.01 s, 10x the rate" in note
    assert "MPC-1pt, OnOff-pred-BW predict with models identified on this rig" in note
    assert "unstable" in note
    assert "docs/findings.md" in note
    assert text.index('id="read-first"') < text.index('id="results-table"')
    conf = _page(out).tables["configurations"]
    mpc = next(r for r in conf if r[0] == "MPC")
    assert "Hu = Hp" in mpc[5]
    assert "None" not in mpc[5]
    vers = dict(_page(out).tables["versions"])
    assert {"daqp", "h5py", "matplotlib", "numba"} <= set(vers)
    assert "the command [V] of a proportional controller or the valve mode of an On/Off one" \
        in text


# -- NaN metrics (issue 23 item 13) -------------------------------------------------------------
def _hand_run(n=40, Ts=0.1, faulted_from=None, timed=True, modes="KEEP", offset=0.0):
    from mpc_muscle.sim import Run

    t = np.arange(n) * Ts
    true = 30.0 + offset + np.sin(t)
    if faulted_from is not None:
        true[t >= faulted_from] = np.nan
    return Run(t=t, reference=np.full(n, 30.0), measured=true.copy(), true=true,
               estimate=np.full(n, np.nan), command=np.zeros(n), mode=[modes] * n,
               step_time=np.full(n, 1e-5 if timed else np.nan), status=["ok"] * n,
               fallback=np.zeros(n, dtype=bool), iterations=np.zeros(n, dtype=np.int64),
               config={"Ts": Ts, "duration": n * Ts, "reference": {"type": "Constant"}})


def _rows_of(runs, skip):
    rows = []
    for (name, load), run in runs.items():
        m = run.metrics(skip=skip)
        rows.append({"controller": name, "label": name, "load_kg": load, "Ts": run.Ts,
                     **{k: m[k] for k, *_ in rp.COLUMNS}})
    return rows


def test_nan_metrics_are_shown_as_na_with_the_reason_and_never_crowned():
    # fc3f2d4: "ValueError: min() arg is an empty sequence" / "cannot convert float NaN to
    # integer", so compare wrote nothing
    from mpc_muscle.configs import resolve

    runs = {("PI", 0.0): _hand_run(faulted_from=1.2),           # the run faulted at 1.2 s
            ("MPC", 0.0): _hand_run(),
            ("AMPC", 0.0): _hand_run(timed=False, offset=0.3)}  # no step times recorded
    rows = _rows_of(runs, skip=0.5)
    rows[2]["switches"] = float("nan")                          # a row read back as NaN
    assert np.isnan(rows[0]["mean_abs_error"])
    assert np.isnan(rows[2]["step_time_median"])
    best = rp.best_per_load(rows)["0"]
    assert best["mean_abs_error"][0] == ["MPC"]                 # n/a is never the best
    assert best["step_time_median"][0] == ["PI", "MPC"]
    assert best["switches"][0] == ["MPC"]
    text = rp.build_report(rows, runs, [resolve(n) for n in ("PI", "MPC", "AMPC")],
                           settings={}, loads=[0.0], skip=0.5, figures=False)
    page = _Page()
    page.feed(text)
    table = {r[0]: r[3:] for r in _data(page.tables["results-table"])[1:]}
    assert table["PI"][:3] == ["n/a1"] * 3
    assert table["MPC"][0] != "n/a"
    assert table["AMPC"][4:] == ["n/a2", "n/a3", "n/a3"], table["AMPC"]
    notes = re.search(r'<ol id="na-notes".*?</ol>', text, re.S).group(0)
    assert "the run faulted" in notes
    assert "t = 1.2 s" in notes
    assert "no step time" in notes
    assert "switches" in notes
    cells = [c for t in page.tables.values() for r in t for c in r]
    assert not [c for c in cells if re.search(r"\bnan\b|\binf\b", c, re.I)], cells
    best_cells = {r[0]: r[1] for r in page.tables["best-table"][1:]}
    assert best_cells["mean |e| [mm]"].startswith("MPC (")


def test_all_na_metric_renders_and_ranks_nothing():
    from mpc_muscle.configs import resolve

    runs = {("PI", 3.5): _hand_run(faulted_from=0.0), ("MPC", 3.5): _hand_run(faulted_from=0.0)}
    rows = _rows_of(runs, skip=0.0)
    best = rp.best_per_load(rows)["3.5"]
    assert best["mean_abs_error"][0] == []
    assert best["supply_time"][0] == []
    text = rp.build_report(rows, runs, [resolve("PI"), resolve("MPC")], settings={},
                           loads=[3.5], skip=0.0, figures=False)
    page = _Page()
    page.feed(text)
    best_cells = {r[0]: r[1] for r in page.tables["best-table"][1:]}
    assert best_cells["mean |e| [mm]"].startswith("n/a")
    assert "no controller" in best_cells["mean |e| [mm]"]


def test_compare_with_a_faulted_run_still_writes_every_output(tmp_path, monkeypatch):
    import mpc_muscle.experiments as ex

    real = ex.run_configuration

    def faulting(config, load_kg=0.0, duration=30.0, **kw):
        run = real(config, load_kg, duration, **kw)
        if getattr(config, "name", config) == "PI":
            run.true[run.t >= 1.5] = np.nan                     # the rig faulted at 1.5 s
        return run

    monkeypatch.setattr(ex, "run_configuration", faulting)
    res = compare(3.0, tmp_path, loads=(0.0,), controllers=["PI", "MPC"], figures=False)
    assert tmp_path / "report.html" in res.files
    assert rp.check_report(tmp_path) == {"compare.csv": True, "compare.json": True}
    text = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "n/a" in text
    assert "the run faulted" in text
    assert "t = 1.5 s" in text


# -- a fair read: the PI at 0.1 s, rows by Ts, warnings judged, error scales ------------------
def test_report_groups_rows_by_ts_with_the_pi_at_the_slow_rate_and_says_why(compared):
    # before (ad5e47c): no PI at Ts 0.1 s in compare; one block of rows per load, green cells
    # ranked across Ts 0.01 s and 0.1 s, the reason only in "Read this first"
    out, res = compared
    assert "PI-Ts0.1" in res.to_dict()
    assert set(res.to_dict()["PI-Ts0.1"]) == {"0", "3.5"}
    text = (out / "report.html").read_text(encoding="utf-8")
    table = re.search(r'<table id="results-table">(.*?)</table>', text, re.S).group(1)
    caption = re.search(r"<caption>(.*?)</caption>", table, re.S).group(1)
    assert "not ranked against each other" in caption
    assert "faster" in caption
    groups = re.findall(r"<tbody[^>]*>(.*?)</tbody>", table, re.S)
    assert len(groups) == 4                          # (0 kg, 0.1 s), (0, 0.01), (3.5, ...)
    page = _Page()
    page.feed(f"<table id='t'>{table}</table>")
    heads = [r[0] for r in page.tables["t"] if len(r) == 1]
    assert [h.split(":")[0] for h in heads] == ["load 0 kg, Ts = 0.1 s", "load 0 kg, Ts = 0.01 s",
                                               "load 3.5 kg, Ts = 0.1 s",
                                               "load 3.5 kg, Ts = 0.01 s"]
    assert "ranked only against each other" in heads[1]
    assert "PI-Ts0.1 is the PI at 0.1 s" in \
        heads[1]
    for body in groups:                              # one Ts per group, marked in the row
        gp = _Page()
        gp.feed(f"<table id='g'>{body}</table>")
        head, *rows = gp.tables["g"]
        ts = head[0].split("Ts = ")[1].split(" s")[0]
        assert rows
        assert {r[2] for r in rows} == {ts}
        cls = "ts-fast" if ts == "0.01" else "ts-slow"
        assert body.count(f'<tr class="{cls}">') == len(rows)
        # green: the lowest mean |e| of this group, whatever the other Ts rows did
        cells = re.findall(r"<tr class=\"ts-\w+\">(.*?)</tr>", body, re.S)
        green = [re.search(r'title="[^"]*">([^<]+)</td>', c).group(1) for c in cells
                 if re.findall(r"<td[^>]*>", c)[3] == '<td class="best">']
        assert green == [min(rows, key=lambda r: float(r[3]))[0]]
    note = re.search(r'<ul id="read-first">(.*?)</ul>', text, re.S).group(1)
    assert "PI-Ts0.1 is the same PI at Ts = 0.1 s" in note
    assert "Fig. 5.3" in note


def test_best_per_group_ranks_each_sampling_period_apart():
    rows = [_row("PI", 0.0, 1.0, 3.0, 5, 1e-6), _row("MPC", 0.0, 1.5, 2.0, 4, 2e-5),
            _row("PI-Ts0.1", 0.0, 4.0, 2.5, 6, 1e-6)]
    rows[0]["Ts"] = 0.01
    assert rp.best_per_load(rows)["0"]["mean_abs_error"][0] == ["PI"]     # one pool
    best = rp.best_per_group(rows)
    assert list(best) == [("0", "0.1"), ("0", "0.01")]                     # slower first
    assert best[("0", "0.1")]["mean_abs_error"] == (["MPC"], 1.5)
    assert best[("0", "0.01")]["mean_abs_error"] == (["PI"], 1.0)
    # valves among 2x the group's best mean |e| (3 mm): PI-Ts0.1 (4 mm) is not crowned
    assert best[("0", "0.1")]["supply_time"] == (["MPC"], 2.0)


def test_each_warning_says_whether_it_is_expected(compared):
    # before: the section said "Warnings (1)" and listed the text alone
    out, res = compared
    text = (out / "report.html").read_text(encoding="utf-8")
    n_ok = sum(rp.warning_expectation(*w)[0] for w in res.warning_records)
    assert f"<h2>Warnings ({len(res.warning_records)}, {n_ok} expected)</h2>" in text
    rows = _page(out).tables["warnings-table"][1:]
    assert rows
    for _name, load, verdict, warning in rows:
        if warning.startswith("ReachWarning") and load != "0":
            assert verdict.startswith("expected: under "), verdict
            assert "identified without load" in \
                verdict, verdict
        else:
            assert verdict.startswith("NOT expected: ")
    ok, why = rp.warning_expectation("MPC", 0.0, "ReachWarning: reference 1 .. 2 mm leaves")
    assert not ok
    assert "without load" in why
    ok, why = rp.warning_expectation("MPC", 3.5, "RuntimeWarning: overflow in exp")
    assert not ok
    assert "read the message" in why
    assert rp.warning_expectation("OnOff-pred", 3.5, "ReachWarning: reference ...")[0]


def test_error_panels_share_a_scale_within_a_load_by_default(compared):
    from mpc_muscle import report_figures as rf

    _, res = compared
    lims = rf.error_limits(res.runs, skip=3.0)                     # default "load"
    for load in (0.0, 3.5):
        own = {n: max(1.2, 1.1 * float(np.nanmax(np.abs(r.error[r.t >= 3.0]))))
               for (n, ld), r in res.runs.items() if ld == load}     # plot_errors' own
        assert {lims[(n, load)] for n in own} == {max(own.values())}
        assert len(set(own.values())) > 1                          # the panels differ alone
    assert lims[("PI", 0.0)] != lims[("PI", 3.5)]
    assert len(set(rf.error_limits(res.runs, 3.0, "all").values())) == 1
    assert set(rf.error_limits(res.runs, 3.0, "panel").values()) == {None}
    sel = {n: r for (n, ld), r in res.runs.items() if ld == 0.0}
    fig = rf.error_panels(sel, 3.0, [lims[(n, 0.0)] for n in sel])
    assert {ax.get_ylim() for ax in fig.axes} == {(-lims[("PI", 0.0)], lims[("PI", 0.0)])}
    own = rf.error_panels(sel, 3.0, [None] * len(sel))
    assert len({ax.get_ylim() for ax in own.axes}) > 1
    with pytest.raises(ValueError, match="error_scale must be one of 'load', 'all', 'panel', got 'shared'"):
        rf.error_limits(res.runs, 3.0, "shared")
    with pytest.raises(ValueError, match="error_scale"):
        compare(1.0, None, loads=(0.0,), controllers=["PI"], error_scale="none")


def test_report_error_scale_option_is_stated_in_the_caption(compared, tmp_path):
    out, res = compared
    text = (out / "report.html").read_text(encoding="utf-8")
    assert text.count("all panels of this load share one scale") == 2
    runs = {k: v for k, v in res.runs.items() if k[0] in ("PI", "MPC")}
    rows = [r for r in res.rows if r["controller"] in ("PI", "MPC")]
    page = rp.build_report(rows, runs, [mm.configs.resolve("PI"), mm.configs.resolve("MPC")],
                           settings={}, loads=[0.0, 3.5], skip=3.0, error_scale="panel")
    assert "each panel has its own scale" in page
    assert "share one scale" not in page
    with pytest.raises(ValueError, match="error_scale"):
        rp.build_report(rows, runs, [], settings={}, loads=[0.0], skip=3.0, error_scale="x")


def test_tracking_overview_is_small_multiples(compared):
    # before: one axes with every controller's displacement on it (9 lines and a legend)
    from mpc_muscle import report_figures as rf

    out, res = compared
    sel = {n: r for (n, ld), r in res.runs.items() if ld == 0.0}
    fig = rf.plot_small_multiples(sel, commands=["PI", "MPC"])
    tops = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert [ax.get_title(loc="left") for ax in tops] == [f"{n} (Ts {r.Ts:g} s)"
                                                         for n, r in sel.items()]
    assert all(len(ax.lines) == 2 for ax in tops)                  # reference + displacement
    assert len(fig.axes) == 2 * len(sel)                           # a command / mode strip each
    assert len({ax.get_ylim() for ax in tops}) == 1                # shared axes
    text = (out / "report.html").read_text(encoding="utf-8")
    assert text.count("one cell each on shared axes") == 2
