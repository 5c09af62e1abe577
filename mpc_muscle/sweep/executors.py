"""Running sweep configurations: serially, on persistent local worker processes, or on Dask.

:func:`run_sweep` returns one row per configuration, in order. Every path guarantees:

* a configuration that raises gives a row with ``status == "error"`` and the message;
* a configuration that runs longer than ``timeout`` seconds is stopped (its worker process is
  killed and replaced; in-process runs get ``SIGALRM``) and gives a ``"timeout"`` error row;
* a worker that dies (killed, out of memory) takes nothing with it: the configuration it was
  running is retried once on a fresh worker, the others it held are handed to other workers;
* each finished row is appended to ``<out>.partial.jsonl`` at once, and the tidy CSV is
  written (atomically) at the end -- also when the sweep is interrupted, with the rows done.

Local workers are started once (``spawn``) and fed batches of configurations, so the package
is imported once per worker, not once per configuration.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from multiprocessing.connection import wait
from typing import Any

from .config import flatten, normalize
from .tidy import PartialRows, write_csv

__all__ = ["DEFAULT_TIMEOUT", "run_one", "run_sweep"]

#: default limit of one configuration's wall time [s]
DEFAULT_TIMEOUT = 300.0
#: how often a configuration whose worker died is tried again on a fresh worker
RETRIES = 1


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def run_one(config: Mapping[str, Any]) -> dict[str, Any]:
    """Build and simulate one configuration; never raises for a failing configuration.

    Returns
    -------
    dict
        The normalised configuration flattened (``controller.Hp``, ``plant.load_kg``, ...),
        ``status`` (``"ok"`` or ``"error"``), the metrics over ``t >= skip`` (missing on
        error), ``wall_time`` [s] (build + simulation + metrics) and ``error`` (one line,
        ``"Type: message"``; ``None`` when ok).
    """
    from ..sim import simulate
    from .config import build

    t0 = time.perf_counter()
    try:
        cfg = normalize(config)
    except Exception as exc:  # recorded, the sweep goes on
        raw = config if isinstance(config, Mapping) else {"config": repr(config)}
        return {**flatten(raw), "status": "error", "wall_time": time.perf_counter() - t0,
                "error": _one_line(exc)}
    row = flatten(cfg)
    try:
        plant, controller, reference, duration, seed = build(cfg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = simulate(plant, controller, reference, duration, seed=seed)
        metrics = run.metrics(skip=float(cfg["skip"]))
    except Exception as exc:  # recorded, the sweep goes on
        return {**row, "status": "error", "wall_time": time.perf_counter() - t0,
                "error": _one_line(exc)}
    return {**row, "status": "ok", **metrics, "wall_time": time.perf_counter() - t0,
            "error": None}


def _error_row(config: Any, message: str, wall_time: float = math.nan) -> dict[str, Any]:
    raw = config if isinstance(config, Mapping) else {}
    return {**flatten(raw), "status": "error", "wall_time": wall_time, "error": message}


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class _Bar:
    """tqdm progress bar on stderr counting finished and failed configurations."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar: Any = None
        self.failed = 0
        if enabled and total > 0:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc="sweep", unit="config", leave=True,
                             dynamic_ncols=True)

    def update(self, ok: bool) -> None:
        self.failed += 0 if ok else 1
        if self._bar is not None:
            if not ok:
                self._bar.set_postfix(failed=self.failed, refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_sweep(configs: Sequence[Mapping[str, Any]], *, jobs: int | None = None,
              dask: Any = None, progress: bool = True, out: str | os.PathLike[str] | None = None,
              timeout: float | None = DEFAULT_TIMEOUT, batch: int | None = None,
              ) -> list[dict[str, Any]]:
    """Run every configuration; rows come back in the order of ``configs``.

    Parameters
    ----------
    configs : sequence of dict
        Plain-data configurations (see :mod:`~mpc_muscle.sweep.config`).
    jobs : int, optional
        Local worker processes (default: the number of cores); 1 runs serially in this
        process. Ignored when ``dask`` is given. Workers are started with ``spawn``, so no
        state of this process (e.g. :func:`mpc_muscle.catalog.add_path`) is inherited: use
        ``$MPC_MUSCLE_MODELS`` for extra catalogue folders.
    dask : str or distributed.Client, optional
        Scheduler address (``"tcp://127.0.0.1:8786"``) or a client (needs the ``dist`` extra;
        the workers need ``mpc_muscle`` installed).
    progress : bool
        Progress bar on stderr.
    out : path, optional
        Tidy CSV of the rows (atomically, at the end); finished rows also go to
        ``<out>.partial.jsonl`` as they come.
    timeout : float or None
        Wall-time limit of one configuration [s] (default 300); None: no limit. In-process
        (``jobs=1``) it is enforced with ``SIGALRM``, on the main thread of POSIX systems only.
    batch : int, optional
        Configurations handed to a worker at a time (default: chosen from the sweep size).

    Returns
    -------
    list of dict
        One row per configuration (see :func:`run_one`), with ``index``. A configuration that
        fails, times out, or whose worker dies twice gives a row with ``status == "error"``.
    """
    configs = [dict(c) if isinstance(c, Mapping) else c for c in configs]
    n = len(configs)
    if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0):
        raise ValueError(f"timeout must be a positive number of seconds or None, got {timeout!r}")
    rows: list[dict[str, Any] | None] = [None] * n
    bar = _Bar(n, progress)
    partial = PartialRows(out)
    finished = False

    def done(i: int, row: dict[str, Any]) -> None:
        row = {"index": i, **row}
        rows[i] = row
        partial.add(row)
        bar.update(row.get("status") == "ok")

    try:
        if dask is not None:
            _run_dask(configs, dask, done, timeout)
        else:
            nj = _cores() if jobs is None else int(jobs)
            if nj < 1:
                raise ValueError(f"jobs must be >= 1, got {jobs!r}")
            nj = min(nj, max(n, 1))
            if nj <= 1:
                _run_serial(configs, done, timeout)
            else:
                _WorkerPool(nj, timeout).run(configs, done, batch)
        finished = True
    finally:
        bar.close()
        out_rows = [r for r in rows if r is not None] if not finished else [
            r if r is not None else {"index": i, **_error_row(c, "sweep: no result")}
            for i, (r, c) in enumerate(zip(rows, configs))]
        if out is not None and out_rows:
            write_csv(out, out_rows)
        partial.close(remove=finished)
    return out_rows


# -- in this process ---------------------------------------------------------------------------
class _Timeout(BaseException):
    """Raised by SIGALRM inside a configuration (not an Exception: run_one must not catch it)."""


def _run_serial(configs: list[Any], done: Callable[[int, dict[str, Any]], None],
                timeout: float | None) -> None:
    use_alarm = (timeout is not None and hasattr(signal, "setitimer")
                 and threading.current_thread() is threading.main_thread())

    def alarm(signum: int, frame: Any) -> None:
        raise _Timeout()

    old = signal.signal(signal.SIGALRM, alarm) if use_alarm else None
    try:
        for i, cfg in enumerate(configs):
            t0 = time.perf_counter()
            try:
                if use_alarm:
                    signal.setitimer(signal.ITIMER_REAL, float(timeout))  # type: ignore[arg-type]
                row = run_one(cfg)
            except _Timeout:
                row = _error_row(cfg, f"timeout: the configuration ran longer than "
                                 f"{timeout:g} s", time.perf_counter() - t0)
            finally:
                if use_alarm:
                    signal.setitimer(signal.ITIMER_REAL, 0.0)
            done(i, row)
    finally:
        if use_alarm:
            signal.signal(signal.SIGALRM, old)


# -- persistent local workers ------------------------------------------------------------------
def _worker_main(conn: Any) -> None:  # pragma: no cover - runs in the worker process
    """Worker loop: receive batches ``[(i, config), ...]``, report ``start`` / ``done``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the parent handles Ctrl-C
    while True:
        try:
            batch = conn.recv()
        except EOFError:
            return
        if batch is None:
            return
        for i, cfg in batch:
            conn.send(("start", i))
            conn.send(("done", i, run_one(cfg)))


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True,
                                name="mpc-muscle-sweep-worker")
        self.proc.start()
        child.close()
        self.pending: deque[int] = deque()     # handed to it, not finished
        self.current: int | None = None        # running now
        self.t_start = 0.0

    def kill(self) -> None:
        try:
            self.proc.kill()
        finally:
            self.proc.join(timeout=5.0)
            self.conn.close()


class _WorkerPool:
    """``jobs`` persistent worker processes with per-configuration timeout and retry."""

    def __init__(self, jobs: int, timeout: float | None) -> None:
        self.jobs, self.timeout = jobs, timeout
        self.ctx = multiprocessing.get_context("spawn")

    def run(self, configs: list[Any], done: Callable[[int, dict[str, Any]], None],
            batch: int | None) -> None:
        """Run ``configs`` on the workers, calling ``done(i, row)`` as each one finishes.

        ``batch`` configurations are handed to a worker at a time (default: chosen from the
        sweep size). The workers are stopped on the way out, also on ``KeyboardInterrupt``.
        """
        _PoolRun(self, configs, done, batch).run()


class _PoolRun:
    """One :meth:`_WorkerPool.run`: the queue, the workers and what each of them holds."""

    def __init__(self, pool: _WorkerPool, configs: list[Any],
                 done: Callable[[int, dict[str, Any]], None], batch: int | None) -> None:
        self.jobs, self.timeout, self.ctx = pool.jobs, pool.timeout, pool.ctx
        self.configs, self.done = configs, done
        self.n = n = len(configs)
        self.bsize = batch if batch else max(1, min(16, n // (self.jobs * 8)))
        self.queue: deque[int] = deque(range(n))
        self.attempts = [0] * n
        self.workers = [_Worker(self.ctx) for _ in range(self.jobs)]
        self.finished = 0
        self.idle_deaths = 0     # workers that died holding no started configuration

    def run(self) -> None:
        """Feed the workers and serve them until every configuration has its row."""
        try:
            for w in self.workers:
                self.feed(w)
            while self.finished < self.n:
                ready = wait([w.conn for w in self.workers]
                             + [w.proc.sentinel for w in self.workers],
                             timeout=self._wait_time())
                for idx, w in enumerate(list(self.workers)):
                    self._serve(idx, w, ready)
        finally:
            self._shutdown()

    def feed(self, w: _Worker) -> None:
        """Hand the next batch of queued configurations to worker ``w``."""
        take = [self.queue.popleft() for _ in range(min(self.bsize, len(self.queue)))]
        if take:
            w.pending.extend(take)
            w.conn.send([(i, self.configs[i]) for i in take])

    def lost(self, w: _Worker, why: str, retry: bool) -> None:
        """Kill worker ``w``: requeue what it held; retry or fail (``why``) its current one."""
        cur = w.current
        rest = [i for i in w.pending if i != cur]
        self.queue.extendleft(reversed(rest))
        if cur is not None:
            self.attempts[cur] += 1
            if retry and self.attempts[cur] <= RETRIES:
                self.queue.appendleft(cur)
            else:
                self.done(cur, _error_row(self.configs[cur], why,
                                          time.perf_counter() - w.t_start))
                self.finished += 1
        w.kill()

    def _wait_time(self) -> float:
        """Return how long to wait for the workers [s]: 1 s, or less until the next timeout."""
        now = time.perf_counter()
        wait_for = 1.0
        if self.timeout is not None:
            for w in self.workers:
                if w.current is not None:
                    wait_for = min(wait_for, w.t_start + self.timeout - now)
        return max(wait_for, 0.0)

    def _serve(self, idx: int, w: _Worker, ready: list[Any]) -> None:
        """Serve worker ``idx``: its messages, its death or timeout (then a new one), food."""
        if w.conn in ready:
            self._receive(w)
        replace = False
        if not w.proc.is_alive():
            self._died(w)
            replace = True
        elif (self.timeout is not None and w.current is not None
              and time.perf_counter() - w.t_start > self.timeout):
            self.lost(w, f"timeout: the configuration ran longer than "
                         f"{self.timeout:g} s", retry=False)
            replace = True
        if replace:
            self.workers[idx] = w = _Worker(self.ctx)
        if not w.pending and self.queue:
            self.feed(w)

    def _receive(self, w: _Worker) -> None:
        """Take worker ``w``'s ``start`` / ``done`` messages; a broken pipe is left to death."""
        try:
            while w.conn.poll():
                msg = w.conn.recv()
                if msg[0] == "start":
                    w.current, w.t_start = msg[1], time.perf_counter()
                else:
                    _, i, row = msg
                    w.pending.remove(i)
                    w.current = None
                    self.done(i, row)
                    self.finished += 1
        except (EOFError, OSError):
            pass

    def _died(self, w: _Worker) -> None:
        """Handle the death of worker ``w``; fail the queue if workers cannot even start."""
        code = w.proc.exitcode
        self.idle_deaths = self.idle_deaths + 1 if w.current is None else 0
        self.lost(w, f"worker: the process died (exit code {code}) twice running "
                     f"this configuration", retry=True)
        if self.idle_deaths > 2 * self.jobs:   # workers cannot even start
            for i in list(self.queue):
                self.done(i, _error_row(self.configs[i], f"worker: worker processes "
                                        f"exit at start (exit code {code})"))
                self.finished += 1
            self.queue.clear()

    def _shutdown(self) -> None:
        """Tell every worker to stop; kill those still alive after 2 s."""
        for w in self.workers:
            try:
                w.conn.send(None)
            except (OSError, EOFError, BrokenPipeError):
                pass
        for w in self.workers:
            w.proc.join(timeout=2.0)
            if w.proc.is_alive():
                w.kill()


# -- Dask ----------------------------------------------------------------------------------------
def _run_dask(configs: list[Any], dask: Any, done: Callable[[int, dict[str, Any]], None],
              timeout: float | None) -> None:
    try:
        import distributed
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueError("--dask needs dask.distributed: pip install 'mpc-muscle[dist]'"
                         ) from None
    own = not isinstance(dask, distributed.Client)
    client = distributed.Client(dask) if own else dask
    try:
        futs = client.map(run_one, configs, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        deadline = (math.inf if timeout is None else
                    time.perf_counter() + timeout * math.ceil(len(futs) / n_workers))
        pending = set(futs)
        while pending and time.perf_counter() < deadline:
            try:
                res = distributed.wait(list(pending),
                                       timeout=max(0.0, min(1.0, deadline - time.perf_counter())),
                                       return_when="FIRST_COMPLETED")
            except (TimeoutError, distributed.TimeoutError):   # nothing finished this second
                continue
            for fut in res.done:
                pending.discard(fut)
                i = index[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # a worker died or the task could not run
                    row = _error_row(configs[i], f"dask: {_one_line(exc)}")
                done(i, row)
        for fut in sorted(pending, key=lambda f: index[f.key]):   # past the deadline
            client.cancel(fut)
            i = index[fut.key]
            done(i, _error_row(configs[i], f"timeout: not finished within the sweep's "
                               f"deadline ({timeout:g} s per configuration)"))
    finally:
        if own:
            client.close()
