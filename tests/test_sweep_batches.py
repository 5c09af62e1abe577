"""How a sweep hands out its configurations (issue 27, item 7): batches, look-ahead, Dask tasks.

Provenance: on 2 cores ``--jobs 2`` was no faster than serial under load and Dask (2 workers)
1.2-2.4x ``--jobs 2``. The pool handed a worker its next batch only after the worker had sent
the last row of the one before (it waited for the parent), in batches of a fixed size (up to
16 runs left on one worker at the end while the other had finished), and a stopped worker tore
its interpreter down (0.3-0.6 s after the last row under load) while the sweep waited; Dask
ran one task per configuration, ~8 ms of scheduler, client and worker CPU each (measured on a
quiet machine; 17% of the sweep's wall time). Most of the loss under load was the load itself:
with other processes keeping one core busy, two workers share the one left. Speed is measured by ``benchmarks/bench_sweep.py``, not here: these tests check the
hand-out itself (with stand-in workers) and that every path still gives the serial rows bit
for bit.
"""

from __future__ import annotations

import pytest

from mpc_muscle import sweep
from mpc_muscle.sweep import TIMING_COLUMNS, executors, grid, pool, run_sweep
from mpc_muscle.sweep.pool import AHEAD, MAX_BATCH, batch_size

BASE = {**sweep.default_config(), "duration": 3.0}


def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


# -- batch sizes -----------------------------------------------------------------------------
def test_batches_shrink_to_single_configurations_as_the_queue_empties():
    assert batch_size(10_000, 2) == MAX_BATCH
    assert batch_size(200, 2) == MAX_BATCH             # 200 // 8 = 25, capped
    assert batch_size(80, 2) == 10
    assert batch_size(7, 2) == 1
    assert batch_size(0, 2) == 1
    assert batch_size(100, 25) == 1


@pytest.mark.parametrize(("left", "workers", "match"), [
    (-1, 2, "left must be a non-negative"),
    (1.5, 2, "left must be a non-negative"),
    (True, 2, "left must be a non-negative"),
    (10, 0, "workers must be an integer >= 1"),
    (10, 2.0, "workers must be an integer >= 1"),
])
def test_batch_size_refuses_bad_input(left, workers, match):
    with pytest.raises(ValueError, match=match):
        batch_size(left, workers)


@pytest.mark.parametrize("batch", [0, -3, 2.5, True, "4"])
def test_run_sweep_refuses_a_bad_batch(batch):
    with pytest.raises(ValueError, match="batch must be an integer >= 1"):
        run_sweep([dict(BASE)], jobs=1, progress=False, batch=batch)


# -- the pool's hand-out, with stand-in workers (no processes) --------------------------------
class _Conn:
    """A worker's pipe: what the parent sent, and the messages the worker 'sent' back."""

    def __init__(self) -> None:
        self.sent: list = []
        self.inbox: list = []

    def send(self, obj) -> None:
        self.sent.append(obj)

    def poll(self) -> bool:
        return bool(self.inbox)

    def recv(self):
        return self.inbox.pop(0)

    def close(self) -> None:
        pass


class _Proc:
    def is_alive(self) -> bool:
        return True


class _FakeWorker(pool._Worker):
    def __init__(self, ctx) -> None:        # no process: the test plays the worker
        from collections import deque

        self.conn, self.proc = _Conn(), _Proc()
        self.pending, self.ends = deque(), deque()
        self.current, self.t_start = None, 0.0

    def batches_sent(self) -> list[list[int]]:
        return [[i for i, _ in b] for b in self.conn.sent if b is not None]


def _finish_one(run, w: _FakeWorker) -> int:
    """Let worker ``w`` run the first configuration it holds; the parent serves it."""
    i = w.pending[0]
    w.conn.inbox += [("start", i), ("done", i, {"status": "ok"})]
    run._serve(run.workers.index(w), w, [w.conn])
    return i


def test_each_worker_holds_its_next_batch_while_it_runs_one(monkeypatch):
    # the old pool fed a worker only once it held nothing: it waited for the parent between
    # batches, and one fixed batch size left a whole batch on one worker at the end
    monkeypatch.setattr(pool, "_Worker", _FakeWorker)
    n = 200
    rows: dict[int, dict] = {}
    run = pool._PoolRun(pool.WorkerPool(2, None), list(range(n)), iter(range(n)), n,
                        rows.__setitem__, None)
    for _ in range(AHEAD):                   # run()'s first hand-out
        for w in run.workers:
            run.feed(w)
    for w in run.workers:
        assert len(w.batches_sent()) == AHEAD
    order: list[int] = []
    step = 0
    while run.finished < n:                  # the two take turns, one run each
        step += 1
        w = run.workers[step % 2] if run.workers[step % 2].pending else run.workers[1 - step % 2]
        order.append(_finish_one(run, w))
        for v in run.workers:                # never idle while configurations are left
            assert v.batches <= AHEAD
            if run.finished + len(run.held) < n:
                assert v.batches >= AHEAD - 1
                assert v.pending
    assert sorted(order) == list(range(n))
    assert sorted(rows) == list(range(n))
    sent = [b for w in run.workers for b in w.batches_sent()]
    assert sorted(i for b in sent for i in b) == list(range(n))     # each handed out once
    sizes = [len(b) for w in run.workers for b in w.batches_sent()]
    assert max(sizes) == MAX_BATCH
    last = [w.batches_sent()[-1] for w in run.workers]
    assert all(len(b) == 1 for b in last)    # the end of the queue: single configurations


def test_a_given_batch_size_is_kept(monkeypatch):
    monkeypatch.setattr(pool, "_Worker", _FakeWorker)
    run = pool._PoolRun(pool.WorkerPool(2, None), list(range(10)), iter(range(10)), 10,
                        lambda i, r: None, 4)
    for w in run.workers:
        run.feed(w)
    assert [len(b) for w in run.workers for b in w.batches_sent()] == [4, 4]


# -- Dask: batches as tasks, a failed batch run again singly (stand-in client) ---------------
class _Future:
    def __init__(self, key: int, configs: list, poison: set) -> None:
        self.key, self.configs, self.poison = key, configs, poison

    def done(self) -> bool:
        return True

    def result(self):
        if any(c in self.poison for c in self.configs):
            raise RuntimeError("worker died")
        return [{"status": "ok", "value": c} for c in self.configs]


class _Client:
    def __init__(self, poison: set) -> None:
        self.poison, self.tasks = poison, []

    def scheduler_info(self) -> dict:
        return {"workers": {"a": {}, "b": {}}}

    def submit(self, fn, configs, pure):
        assert fn is executors.run_batch
        assert pure is False
        self.tasks.append(list(configs))
        return _Future(len(self.tasks), list(configs), self.poison)

    def cancel(self, fut) -> None:  # pragma: no cover - nothing overruns here
        raise AssertionError("nothing should time out")


class _Dist:
    TimeoutError = TimeoutError

    class _Res:
        def __init__(self, done) -> None:
            self.done = set(done)

    @staticmethod
    def wait(futs, timeout, return_when):
        return _Dist._Res(futs)


def test_dask_tasks_are_batches_and_a_failed_batch_runs_again_singly(monkeypatch):
    monkeypatch.setattr(executors, "error_row",
                        lambda cfg, why, *a: {"status": "error", "value": cfg, "error": why})
    n = 200
    client = _Client(poison={17})
    rows: dict[int, dict] = {}
    executors._DaskRun(_Dist, client, list(range(n)), iter(range(n)), rows.__setitem__,
                       300.0, None, n).run()
    assert sorted(rows) == list(range(n))
    assert [rows[i]["status"] for i in range(n)] == ["ok"] * 17 + ["error"] + ["ok"] * 182
    assert rows[17]["error"] == "dask: RuntimeError: worker died"
    assert all(rows[i]["value"] == i for i in range(n))
    assert len(client.tasks) < n / 3                    # one task per configuration before
    first = next(t for t in client.tasks if 17 in t)
    assert len(first) > 1
    singles = [t for t in client.tasks if len(t) == 1 and t[0] in first]
    assert sorted(t[0] for t in singles) == sorted(first)   # each of the failed batch alone


# -- every path gives the serial rows bit for bit -------------------------------------------
@pytest.fixture(scope="module")
def mixed() -> list[dict]:
    """24 short runs of four controller kinds (unequal costs), distinct seeds."""
    cfgs = grid(BASE, controller=["PI", "MPC", "AMPC", "OnOff-pred"], seed=list(range(6)))
    return cfgs


@pytest.fixture(scope="module")
def serial(mixed) -> list[dict]:
    rows = run_sweep(mixed, jobs=1, progress=False)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    return rows


@pytest.mark.parametrize("batch", [None, 1, 5])
def test_two_workers_give_the_serial_rows_whatever_the_batches(mixed, serial, batch):
    rows = run_sweep(mixed, jobs=2, progress=False, batch=batch)
    assert _deterministic(rows) == _deterministic(serial)


def test_dask_runs_batches_and_gives_the_serial_rows(mixed, serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        with distributed.get_task_stream(client) as ts:
            rows = run_sweep(mixed, dask=client, progress=False)
        tasks = [t for t in ts.data if "run_batch" in str(t.get("key", ""))]
    assert _deterministic(rows) == _deterministic(serial)
    assert 1 <= len(tasks) < len(mixed)          # one task per configuration before


# -- two names for one parameter ---------------------------------------------------------------
@pytest.mark.parametrize("axes", [{"load": [0.0, 3.5], "load_kg": [0.0]},
                                  {"Hp": [4, 5], "controller.Hp": [6]},
                                  {"load_kg": [3.5], "plant.load_kg": [0.0]}])
def test_a_grid_refuses_two_names_of_one_parameter(axes):
    # a new user's sweep: load=0,3.5 load_kg=0 ran 4 configurations, all at 0 kg, the later
    # name silently winning
    with pytest.raises(ValueError, match="name the same parameter"):
        grid(BASE, **axes)


def test_the_cli_grid_refuses_two_names_of_one_parameter():
    from mpc_muscle.sweep.grid import parse_grid

    with pytest.raises(ValueError, match="name the same parameter"):
        parse_grid(["controller=PI,MPC", "load=0,3.5", "load_kg=0"])
