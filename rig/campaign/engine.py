"""The campaign engine: independent tasks on Dask distributed, results as they arrive.

Why Dask and not a pool of our own: a campaign is thousands of independent, CPU-bound,
deterministic runs. Dask distributed schedules them on every core of this machine (a
LocalCluster of single-threaded worker processes) or on an existing cluster (``dask
scheduler`` and ``dask worker`` on other machines), reschedules a task whose worker dies
and hands back results as they complete: what a campaign needs, without a scheduler of
ours to trust.

API (``rig campaign``, ``rig replay --controllers LOG...``, ``rig bench campaign`` and
the fault sweep of issue 20 use it as it is)::

    from rig.campaign.engine import Task, run_tasks

    tasks = [Task(key="p0001", payload={...}), ...]   # unique keys; picklable payloads
                                                      # (or callables made at submission)
    for res in run_tasks(tasks, fn, workers=None, scheduler=None, on_result=None):
        res.key        # the task's key
        res.value      # what fn(payload) returned (None when it raised)
        res.error      # None, or one line: the exception fn raised (describe())
        res.lost       # True: the task's workers died (Dask's allowed failures, 3)
        res.worker     # "HOST:PID" of the worker process that ran it
        res.wall_s     # wall time of fn on the worker [s]

or, to run several batches on one cluster (start-up paid once)::

    with Engine(workers=2) as eng:
        for res in eng.run(tasks, fn):
            ...

``fn`` runs on the workers: a module-level function of an installed module (it is
pickled by reference, so every worker must have the project installed), taking one
payload. A payload carries everything its task needs as values (configuration as text,
a log as bytes when the workers do not share this machine's files: ``Engine.shared``
tells); nothing assumes a shared file system.

Guarantees:
  * every task yields exactly one Result, in completion order (not submission order);
  * an exception inside ``fn`` is that task's ``error``, never the end of the batch;
  * a worker killed mid-task loses nothing: Dask reschedules the task on another worker
    (up to ``distributed.scheduler.allowed-failures`` deaths per task; after that the
    Result is ``lost``); deterministic tasks give the same value wherever they run;
  * Ctrl-C (KeyboardInterrupt) or SIGTERM in the engine: the tasks not finished are
    cancelled, the cluster is closed (a LocalCluster's workers ignore SIGINT so that a
    terminal's Ctrl-C, sent to the whole process group, reaches only the engine), and
    KeyboardInterrupt propagates to the caller; results yielded before are final;
  * at most ``2 x (worker threads)`` tasks are in flight at once (the others wait in the
    engine), so a batch of 100 000 tasks or of large payloads does not flood the
    scheduler's memory, and a lost worker takes at most its own tasks with it.

Workers: ``workers=None`` starts a LocalCluster of os.cpu_count() worker processes, one
thread each (``processes=True``: our runs hold the GIL); ``workers=N`` N of them;
``scheduler="tcp://HOST:8786"`` connects to an existing cluster instead (refused as a
UserError, one line, when it cannot be reached or no worker joins within
``worker_wait_s``). The engine and every worker run with one BLAS thread (rig/blas.py),
as the `rig` command does.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator
from urllib.parse import urlsplit

from rig.blas import blas_env, one_blas_thread

one_blas_thread()        # before distributed (numpy) is imported, as the rig command does

from distributed import WorkerPlugin  # noqa: E402

from rig.errors import UserError, describe  # noqa: E402

__all__ = ["Task", "Result", "Engine", "run_tasks", "worker_name", "CONNECT_TIMEOUT_S",
           "WORKER_WAIT_S"]

CONNECT_TIMEOUT_S = 10.0     # s, to reach a scheduler given with --scheduler
WORKER_WAIT_S = 60.0         # s, for the first worker to join that scheduler


@dataclass(frozen=True)
class Task:
    """One unit of work: ``key`` unique within the batch, ``payload`` picklable (or a
    callable returning it, called when the task is submitted: a large payload such as a
    log's bytes is then read only when its turn comes)."""
    key: str
    payload: Any


@dataclass
class Result:
    key: str
    value: Any = None
    error: str | None = None
    lost: bool = False
    worker: str = ""
    wall_s: float = 0.0


def worker_name() -> str:
    """HOST:PID of this process (the result table's `worker` column)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _call(fn: Callable, payload: Any) -> dict:
    """Runs on the worker: fn(payload), its exception as one line, where and how long."""
    t0 = time.perf_counter()
    try:
        value, error = fn(payload), None
    except Exception as exc:  # noqa: BLE001 - the task's error is its result
        value, error = None, describe(exc)
    return {"value": value, "error": error, "worker": worker_name(),
            "wall_s": time.perf_counter() - t0}


class _WorkerSetup(WorkerPlugin):
    """A Dask worker plugin (setup(worker) on every worker, also those that join or are
    restarted later): one BLAS thread for the worker's children (the log writer; the
    nanny already gives the worker itself distributed's pre-spawn OMP/MKL/OPENBLAS = 1),
    and for a LocalCluster's workers SIGINT ignored: a terminal's Ctrl-C goes to the
    whole process group, and only the engine is to act on it."""
    name = "rig-campaign-setup"

    def __init__(self, ignore_sigint: bool):
        self.ignore_sigint = ignore_sigint

    def setup(self, worker=None) -> None:
        one_blas_thread()
        if self.ignore_sigint and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _check_reachable(address: str, timeout: float) -> None:
    """A tcp:// scheduler address that refuses connections is one line now, not after
    Dask's connect retries."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme not in ("tcp", ""):
        return                                  # tls://, ucx://: Dask's own connect judges
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        raise UserError(f"--scheduler {address}: not an address tcp://HOST:PORT") from None
    if not host or not port:
        raise UserError(f"--scheduler {address}: not an address tcp://HOST:PORT")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise UserError(f"--scheduler {address}: cannot reach the scheduler: {why}") from None


def _versions() -> dict:
    """Runs on each worker: the project's version and where it is imported from."""
    import rig
    return {"version": rig.__version__, "path": os.path.dirname(rig.__file__)}


class Engine:
    """A Dask client on a LocalCluster (``workers``) or an existing ``scheduler``."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 connect_timeout: float = CONNECT_TIMEOUT_S,
                 worker_wait_s: float = WORKER_WAIT_S):
        if workers is not None and workers < 1:
            raise UserError(f"--workers {workers}: must be at least 1")
        self.workers, self.scheduler = workers, scheduler
        self.connect_timeout, self.worker_wait_s = connect_timeout, worker_wait_s
        self.client = None
        self.cluster = None
        self.local = scheduler is None

    # -- life ---------------------------------------------------------------------------
    def __enter__(self) -> "Engine":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        one_blas_thread()
        from distributed import Client
        if self.scheduler is not None:
            _check_reachable(self.scheduler, self.connect_timeout)
            try:
                self.client = Client(self.scheduler, timeout=self.connect_timeout)
            except (OSError, TimeoutError) as exc:
                raise UserError(f"--scheduler {self.scheduler}: cannot connect: "
                                f"{' '.join(str(exc).split()) or type(exc).__name__}") from None
            try:
                self.client.wait_for_workers(1, timeout=self.worker_wait_s)
            except TimeoutError:
                self.close()
                raise UserError(f"--scheduler {self.scheduler}: no worker joined within "
                                f"{self.worker_wait_s:g} s (start `dask worker "
                                f"{self.scheduler}` on the worker machines)") from None
            self._check_versions()
        else:
            from distributed import LocalCluster
            n = self.workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        # the cluster's own log off: what goes wrong in
                                        # a task is its result; a closing worker's
                                        # heartbeat error under load is no news
                                        dashboard_address=None, silence_logs=logging.CRITICAL,
                                        env=blas_env(),
                                        # its HTTP server on a free port, not 8787
                                        scheduler_kwargs={"dashboard_address": ":0"})
            self.client = Client(self.cluster)
        self.client.register_plugin(_WorkerSetup(ignore_sigint=self.local),
                                    name=_WorkerSetup.name)

    def _check_versions(self) -> None:
        """Every worker runs this project's version (a stale install elsewhere would
        give other results under the same point keys)."""
        import rig
        seen = self.client.run(_versions)
        other = {w: v for w, v in seen.items() if v["version"] != rig.__version__}
        if other:
            w, v = next(iter(other.items()))
            raise UserError(f"--scheduler {self.scheduler}: worker {w} runs empact-rig "
                            f"{v['version']} ({v['path']}), this is {rig.__version__}: "
                            f"install the same version on every worker")

    def close(self) -> None:
        for obj in (self.client, self.cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:      # noqa: BLE001 - closing after a failure: best effort
                    pass
        self.client = self.cluster = None

    # -- facts ----------------------------------------------------------------------------
    def threads(self) -> int:
        """Worker threads in the cluster now."""
        return max(1, sum(self.client.nthreads().values()))

    def shared(self, check: Callable, *args) -> bool:
        """Whether ``check(*args)`` is true on every worker now (e.g. that a directory or
        a set of files of this machine is visible there: rig.campaign.point.sees)."""
        if self.local:
            return bool(check(*args))
        try:
            seen = self.client.run(check, *args)
        except Exception:          # noqa: BLE001 - a worker that cannot answer does not share
            return False
        return bool(seen) and all(bool(v) for v in seen.values())

    # -- running --------------------------------------------------------------------------
    def run(self, tasks: Iterable[Task], fn: Callable,
            on_result: Callable[[Result], None] | None = None) -> Iterator[Result]:
        """Results of ``fn(task.payload)`` for every task, as they complete (see the
        module docstring for the guarantees)."""
        from distributed import as_completed
        pending = deque(tasks)
        keys = [t.key for t in pending]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise ValueError(f"task key {dup!r} is not unique")
        prefix = f"rig-{uuid.uuid4().hex[:12]}"      # never another client's key
        inflight: dict = {}
        done = as_completed()
        client = self.client

        def fill() -> None:
            limit = 2 * self.threads()
            while pending and len(inflight) < limit:
                t = pending.popleft()
                payload = t.payload() if callable(t.payload) else t.payload
                fut = client.submit(_call, fn, payload, key=f"{prefix}-{t.key}", pure=False)
                inflight[fut.key] = (fut, t)
                done.add(fut)

        old_term = _sigterm_as_interrupt()
        try:
            fill()
            while inflight:
                fut = next(done)
                _, t = inflight.pop(fut.key)
                res = _collect(fut, t)
                fut.release()
                fill()
                if on_result is not None:
                    on_result(res)
                yield res
        except (KeyboardInterrupt, GeneratorExit):
            futures = [f for f, _ in inflight.values()]
            if futures:
                try:
                    client.cancel(futures)
                except Exception:      # noqa: BLE001 - the cluster may be going down
                    pass
            raise
        finally:
            _restore_sigterm(old_term)


def _collect(fut, task: Task) -> Result:
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker
    try:
        out = fut.result()
    except KilledWorker as exc:
        return Result(task.key, error=f"lost: {' '.join(str(exc).split())}", lost=True)
    except FutureCancelledError as exc:
        return Result(task.key, error=f"lost: cancelled ({' '.join(str(exc).split())})",
                      lost=True)
    except Exception as exc:   # noqa: BLE001 - transport, pickling: the task's row says so
        return Result(task.key, error=describe(exc))
    return Result(task.key, value=out["value"], error=out["error"], worker=out["worker"],
                  wall_s=out["wall_s"])


def _sigterm_as_interrupt():
    """SIGTERM ends a batch as Ctrl-C does (main thread only; the old handler back after)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _restore_sigterm(old) -> None:
    if old is not None:
        signal.signal(signal.SIGTERM, old)


def run_tasks(tasks: Iterable[Task], fn: Callable, workers: int | None = None,
              scheduler: str | None = None,
              on_result: Callable[[Result], None] | None = None) -> Iterator[Result]:
    """``Engine(workers, scheduler).run(tasks, fn, on_result)`` with the cluster started
    for the batch and closed after it (also on Ctrl-C)."""
    with Engine(workers=workers, scheduler=scheduler) as eng:
        yield from eng.run(tasks, fn, on_result)
