"""The one metric table (mpc_muscle.metrics.METRICS) and the front ends that read it.

Issue 25 item 5: the metric names, units and labels lived in five places (report, the CLI's
``simulate`` printout, the sweep's table and columns, ``Run.metrics``, compare's keys). Each
now reads the table; ``Run.metrics`` computes exactly its keys, and no module outside the table
types a list of metric keys again.
"""

from __future__ import annotations

import ast

import pytest
from conftest import REPO

from mpc_muscle import metrics
from mpc_muscle.cli import runs
from mpc_muscle.controllers import PI
from mpc_muscle.experiments import METRIC_KEYS, tidy_csv
from mpc_muscle.references import thesis_sine
from mpc_muscle.rig import VirtualRig
from mpc_muscle.sim import simulate
from mpc_muscle.sweep import config as sweep_config

KEYS = tuple(m.key for m in metrics.METRICS)


def test_run_metrics_computes_exactly_the_table_in_its_order():
    run = simulate(VirtualRig(Ts=0.01, seed=0), PI(kp=0.65, ki=12.12, Ts=0.01),
                   thesis_sine(0.0), 0.5, seed=0)
    m = run.metrics()
    assert tuple(m) == KEYS
    for key, value in m.items():        # a count is an int, the rest floats
        assert isinstance(value, int if metrics.metric(key).fmt == "d" else float), key


def test_front_ends_take_names_units_and_labels_from_the_table():
    assert tuple(runs.METRIC_UNITS) == KEYS
    assert runs.METRIC_UNITS["step_time_p99"] == ("step time p99", 1e3, "ms")
    assert runs.METRIC_UNITS["switches"] == ("switches", 1.0, "")
    assert sweep_config.METRIC_COLUMNS == KEYS
    assert sweep_config.TIMING_COLUMNS == ("wall_time", "step_time_median", "step_time_p99")
    assert METRIC_KEYS == KEYS[:-1]                       # compare leaves out the diagnostics
    header = tidy_csv([]).strip().split(",")
    assert header[4:] == ["mean_abs_error [mm]", "max_abs_error [mm]", "rms_error [mm]",
                          "supply_time [s]", "switches", "step_time_median [s]",
                          "step_time_p99 [s]"]


def test_metric_entries_state_label_unit_direction_and_show_values():
    assert len(set(KEYS)) == len(KEYS)
    for m in metrics.METRICS:
        assert m.label
        assert m.description
        assert m.better in ("lower", "higher")
        assert m.group in metrics.METRIC_GROUPS
    rms = metrics.metric("rms_error")
    assert (rms.header, rms.unit, rms.show(1.23456)) == ("RMS e [mm]", "mm", "1.23")
    p99 = metrics.metric("step_time_p99")
    assert (p99.header, p99.show(2.5e-5)) == ("step time p99 [ms]", "0.025")
    assert metrics.metric("switches").show(7) == "7"
    assert metrics.metric("switches").header == "switches"
    assert rms.show(float("nan")) == "n/a"
    assert metrics.metric_keys("valve") == ("supply_time", "switches")


@pytest.mark.parametrize(("call", "match"), [
    (lambda: metrics.metric("rms"), r"metric must be one of 'mean_abs_error', .*got 'rms'"),
    (lambda: metrics.metric_keys("errors"), r"metric group must be one of .*did you mean "
                                             r"'error'"),
    (lambda: metrics.Metric("k", "k", "mm", "d", "error", better="smaller"),  # type: ignore
     r"better must be one of 'lower', 'higher'"),
])
def test_bad_metric_lookups_name_the_choices(call, match):
    with pytest.raises(ValueError, match=match):
        call()


#: modules that may spell out several metric keys: the table itself, and the computation of
#: the values (held equal to the table above)
HOMES = {"metrics.py", "sim.py"}
#: switched by helper H in the same issue (report.py takes its columns from the table)
PENDING: set[str] = set()


def _key_lists(tree: ast.AST):
    """Literal tuples / lists / sets / dict keys naming three or more metric keys."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            elts = node.elts
        elif isinstance(node, ast.Dict):
            elts = [k for k in node.keys if k is not None]
        else:
            continue
        named = {e.value for e in elts if isinstance(e, ast.Constant) and e.value in KEYS}
        if len(named) >= 3:
            yield node.lineno, sorted(named)


def test_no_module_types_the_metric_keys_again():
    found = []
    for f in sorted((REPO / "mpc_muscle").rglob("*.py")):
        rel = f.relative_to(REPO / "mpc_muscle").as_posix()
        if rel in HOMES | PENDING:
            continue
        found += [f"{rel}:{line}: {keys}" for line, keys in _key_lists(ast.parse(f.read_text()))]
    assert not found, "metric keys typed outside mpc_muscle.metrics:\n" + "\n".join(found)
