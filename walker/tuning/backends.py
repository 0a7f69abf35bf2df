"""Evaluation backends of ``walker tune``: a candidate travels as scenario YAML to a worker that
evaluates it under a time limit; serial, local processes or a Dask cluster (see :mod:`walker.tuning.run`)."""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import math
import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from collections import deque
from typing import Callable, NamedTuple

from ..model.scenario import load_scenario, validate
from ..studies.reporting import jsonable as _jsonable
from .objectives import EvalResult, Objective
from .space import TuningError

DEFAULT_TIMEOUT_S = 600.0
DASK_CONNECT_TIMEOUT_S = 30.0


class Task(NamedTuple):
    """One candidate: its key and its scenario as YAML text (``dump_scenario``), which any
    worker turns back into the identical dataclass (floats round-trip exactly)."""

    generation: int
    index: int
    scenario: str


class EvaluationTimeout(BaseException):
    """Raised inside an evaluation that exceeds its time limit (a BaseException so that the
    objective's own ``except Exception`` does not swallow it)."""


@contextlib.contextmanager
def _time_limit(seconds):
    if not seconds:
        yield
        return
    if threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer"):
        def _alarm(signum, frame):
            raise EvaluationTimeout(f"timed out after {seconds:g} s")

        old = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
        return
    # a worker thread (Dask): raise asynchronously in it; lands at its next Python bytecode
    tid, lock, state = threading.get_ident(), threading.Lock(), {"done": False}

    def _fire():
        time.sleep(seconds)
        with lock:
            if not state["done"]:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), ctypes.py_object(EvaluationTimeout))

    threading.Thread(target=_fire, daemon=True, name="walker-tune-time-limit").start()
    try:
        yield
    finally:
        with lock:
            state["done"] = True





def failure(objective_or_cost, error: str, wall_s: float = 0.0) -> dict:
    cost = objective_or_cost.fail_cost if isinstance(objective_or_cost, Objective) else float(objective_or_cost)
    return {"cost": cost, "fell": True, "fall_time_s": None, "info": {}, "error": error, "wall_s": wall_s, "pid": None}


_PREPARED: set = set()


def _prepare(objective: Objective) -> None:
    key = type(objective).__qualname__
    if key not in _PREPARED:
        objective.prepare()
        _PREPARED.add(key)


def evaluate_task(objective: Objective, scenario, timeout=None, generation=None) -> dict:
    """Evaluate one candidate (in a worker): never raises for the objective's faults.

    ``scenario``: YAML text of ``objective.schema`` (loaded and checked here) or an instance.
    ``generation``: the candidate's generation, passed to ``objective.evaluate_at`` (per-generation
    draws of the cost, e.g. the push trials); None calls ``objective.evaluate``.
    Returns ``{cost, fell, fall_time_s, info, error, wall_s, pid}``; a failure has
    ``cost = objective.fail_cost`` and the error (traceback) in ``error``.
    """
    t0 = time.perf_counter()
    try:
        with _time_limit(timeout):
            _prepare(objective)
            if isinstance(scenario, str):
                scenario = load_scenario(objective.schema, scenario)
            else:
                validate(scenario)
            r = objective.evaluate(scenario) if generation is None else objective.evaluate_at(scenario, generation)
            if not isinstance(r, EvalResult):
                raise TypeError(f"{type(objective).__name__}.evaluate returned {type(r).__name__}, not EvalResult")
            cost = float(r.cost)
    except EvaluationTimeout:
        return failure(objective, f"EvaluationTimeout: timed out after {timeout:g} s", time.perf_counter() - t0)
    except Exception:
        return failure(objective, traceback.format_exc(limit=8), time.perf_counter() - t0)
    wall = time.perf_counter() - t0
    if not math.isfinite(cost):
        out = failure(objective, f"non-finite cost {cost!r}", wall)
        out["info"] = _jsonable(r.info)
        return out
    ft = None if r.fall_time is None or not math.isfinite(float(r.fall_time)) else float(r.fall_time)
    return {"cost": cost, "fell": bool(r.fell), "fall_time_s": ft, "info": _jsonable(r.info), "error": None,
            "wall_s": wall, "pid": os.getpid()}


def _warm(objective: Objective, pause: float = 0.05) -> int:
    _prepare(objective)
    time.sleep(pause)
    return os.getpid()


OnResult = Callable[[Task, dict], None]


class SerialBackend:
    """Evaluate in this process, one after the other (``--workers 0``; a crash ends the run)."""

    description = "in-process"

    def __init__(self, timeout=None):
        self.timeout = timeout

    def run(self, objective: Objective, tasks, on_result: OnResult) -> None:
        for t in tasks:
            on_result(t, evaluate_task(objective, t.scenario, self.timeout, t.generation))

    def close(self) -> None:
        pass


class ProcessBackend:
    """Local worker processes (``concurrent.futures.ProcessPoolExecutor``, spawn context).

    At most ``workers`` candidates are in flight. When a worker process dies the pool is
    rebuilt and the candidates that were in flight are re-run one at a time: the one whose
    run kills its worker again gets the fail cost ("worker process died"). A candidate
    without a result ``timeout + grace_s`` seconds after submission (stuck where the
    in-worker time limit cannot reach it) gets the fail cost; the pool is killed and the
    others in flight are re-submitted.
    """

    def __init__(self, workers: int, timeout=None, grace_s=None):
        self.workers = max(1, int(workers))
        self.timeout = timeout
        self.grace_s = grace_s if grace_s is not None else max(10.0, 0.2 * (timeout or 0.0))
        self.description = f"{self.workers} local worker process{'es' if self.workers > 1 else ''}"
        self._ex = None
        self._procs: dict = {}

    def _start(self, objective):
        self._ex = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"))
        warm = [self._ex.submit(_warm, objective) for _ in range(self.workers)]
        cf.wait(warm)
        for f in warm:
            f.result()  # an objective that cannot even be imported in a worker is a setup error: raise
        self._snapshot()

    def _snapshot(self):
        self._procs.update(getattr(self._ex, "_processes", None) or {})

    def _exit_codes(self) -> list:
        """Exit codes of the pool's processes, the dead worker's first (the executor SIGTERMs
        the others when it breaks). A dying process closes its pipes before its exit status
        exists, so wait for it: 2 s, and up to 10 s more while only SIGTERM codes are known."""
        def collect(seconds):
            deadline = time.monotonic() + seconds
            for p in self._procs.values():
                with contextlib.suppress(Exception):
                    if p.exitcode is None:
                        p.join(max(deadline - time.monotonic(), 0.0))
            return {p.exitcode for p in self._procs.values() if p.exitcode is not None}

        codes = collect(2.0)
        if not codes - {-signal.SIGTERM} and any(p.exitcode is None for p in self._procs.values()):
            codes = collect(10.0)
        return sorted(codes, key=lambda c: (c == -signal.SIGTERM, c))

    def _kill(self):
        if self._ex is None:
            return
        self._snapshot()
        for p in self._procs.values():
            with contextlib.suppress(Exception):
                if p.is_alive():
                    p.kill()
        with contextlib.suppress(Exception):
            self._ex.shutdown(wait=False, cancel_futures=True)
        for p in self._procs.values():
            with contextlib.suppress(Exception):
                p.join(5)
        self._ex, self._procs = None, {}

    def run(self, objective: Objective, tasks, on_result: OnResult) -> None:
        pending, suspects = deque(tasks), deque()
        inflight: dict = {}  # future -> (task, submitted at)
        alone = None  # the suspect running in isolation

        def submit(queue: deque):
            t = queue[0]
            inflight[self._ex.submit(evaluate_task, objective, t.scenario, self.timeout, t.generation)] = (t, time.monotonic())
            queue.popleft()
            return t

        try:
            while pending or suspects or inflight:
                if self._ex is None:
                    self._start(objective)
                broken = False
                try:
                    if suspects:
                        if not inflight:
                            alone = submit(suspects)
                    else:
                        alone = None
                        while pending and len(inflight) < self.workers:
                            submit(pending)
                except cf.process.BrokenProcessPool:  # a worker died since the last wait
                    broken = True
                self._snapshot()
                wait_s = 1.0
                if self.timeout and inflight:
                    first = min(t0 for _, t0 in inflight.values())
                    wait_s = min(wait_s, max(first + self.timeout + self.grace_s - time.monotonic(), 0.0) + 0.01)
                done, _ = cf.wait(list(inflight), timeout=0 if broken else wait_s, return_when=cf.FIRST_COMPLETED)
                lost = []
                for f in done:
                    task, _ = inflight.pop(f)
                    try:
                        r = f.result()
                    except cf.process.BrokenProcessPool:
                        lost.append(task)
                        continue
                    except Exception as e:  # e.g. the scenario does not pickle
                        r = failure(objective, f"could not run the evaluation: {type(e).__name__}: {e}")
                    on_result(task, r)
                if lost or broken:
                    lost += [task for task, _ in inflight.values()]
                    inflight.clear()
                    codes = self._exit_codes()
                    self._kill()
                    if alone is not None and lost == [alone]:
                        on_result(alone, failure(objective, f"worker process died (exit code {codes[0] if codes else '?'})"))
                        alone = None
                    else:
                        suspects.extend(sorted(lost, key=lambda t: t.index))
                    continue
                if self.timeout and inflight:
                    now = time.monotonic()
                    expired = [f for f, (_, t0) in inflight.items() if now - t0 > self.timeout + self.grace_s]
                    if expired:
                        for f in expired:
                            task, t0 = inflight.pop(f)
                            on_result(task, failure(objective, f"EvaluationTimeout: no result {now - t0:.0f} s after submission "
                                                               f"(time limit {self.timeout:g} s): worker killed", now - t0))
                        pending.extendleft(sorted((t for t, _ in inflight.values()), key=lambda t: -t.index))
                        inflight.clear()
                        self._kill()
        except BaseException:
            self._kill()
            raise

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex, self._procs = None, {}


def _executing_keys(dask_worker) -> list:
    return [str(ts.key) for ts in dask_worker.state.executing]


class DaskBackend:
    """Dask distributed (``--scheduler tcp://HOST:PORT`` or a ``distributed.Client``).

    Every candidate is one task (``pure=False``). The in-worker time limit raises in the
    worker thread (at its next Python bytecode: a Drake simulation with Python blocks is
    interrupted, a blocking C call is not); a task still running ``grace_s`` after its limit
    (counted from when a worker is seen executing it) gets the fail cost, is cancelled and
    its worker is restarted (``Client.restart_workers``: workers need a nanny, the default of
    ``dask worker``). A task whose worker dies is retried by Dask on other workers; after
    the scheduler's ``allowed-failures`` (default 3) it fails with ``KilledWorker``. As Dask
    blames every task that was on a dying worker, such a task is run once more alone, after
    the others: ``KilledWorker`` again → fail cost.
    """

    def __init__(self, scheduler, timeout=None, grace_s=None, poll_s: float = 1.0):
        try:
            import distributed  # lazy: Dask is an optional dependency (the 'dask' extra)
        except ImportError as e:
            raise TuningError("--scheduler needs Dask distributed: pip install 'dask[distributed]' "
                              "(the walker[dask] extra)") from e
        self._own = not isinstance(scheduler, distributed.Client)
        try:
            self.client = distributed.Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False) \
                if self._own else scheduler
        except OSError as e:
            raise TuningError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from e
        self.timeout = timeout
        self.grace_s = grace_s if grace_s is not None else max(10.0, 0.2 * (timeout or 0.0))
        self.poll_s = poll_s
        self.description = f"Dask scheduler {self.client.scheduler.address}"
        self._token = os.urandom(4).hex()

    def _submit(self, objective, t: Task):
        key = f"walker-tune-{self._token}-g{t.generation}-i{t.index}-{time.monotonic_ns()}"
        return self.client.submit(evaluate_task, objective, t.scenario, self.timeout, t.generation, key=key, pure=False)

    def run(self, objective: Objective, tasks, on_result: OnResult) -> None:
        futs = {self._submit(objective, t): t for t in tasks}
        suspects, alone = deque(), None  # KilledWorker blames every task of a dying worker: re-run those alone
        started: dict = {}  # key -> (first seen executing, worker address), filled by the poller thread
        stop = threading.Event()

        def poll():  # in a thread: client.run can block for the connect timeout while a worker dies
            while not stop.wait(self.poll_s):
                with contextlib.suppress(Exception):
                    seen = self.client.run(_executing_keys)
                    now = time.monotonic()
                    for addr, keys in seen.items():
                        for k in keys:
                            started.setdefault(k, (now, addr))

        if self.timeout:
            threading.Thread(target=poll, daemon=True, name="walker-tune-dask-poll").start()
        progress, n_started = time.monotonic(), 0
        try:
            while futs or suspects:
                if not futs:
                    alone = suspects.popleft()
                    futs[self._submit(objective, alone)] = alone
                done = [f for f in futs if f.done()]  # (distributed.wait needs a default client)
                if done:
                    progress = time.monotonic()
                else:
                    time.sleep(0.02)
                for f in done:
                    t = futs.pop(f)
                    try:
                        r = f.result()
                    except Exception as e:  # KilledWorker, a lost or cancelled task…
                        if type(e).__name__ == "KilledWorker" and t is not alone:
                            suspects.append(t)
                            continue
                        r = failure(objective, f"{type(e).__name__}: {e}")
                    on_result(t, r)
                if self.timeout and futs:
                    now = time.monotonic()
                    if len(started) != n_started:
                        n_started, progress = len(started), now
                    for f in [f for f in futs if f.key in started and now - started[f.key][0] > self.timeout + self.grace_s]:
                        t = futs.pop(f)
                        f.cancel()
                        addr = started[f.key][1]
                        try:  # the stuck thread never returns: restart its worker (needs a nanny)
                            self.client.restart_workers([addr], timeout=120)
                            what = f"worker {addr} restarted"
                        except Exception as e:
                            what = f"could not restart worker {addr}: {type(e).__name__}: {e}"
                        on_result(t, failure(objective, f"EvaluationTimeout: still running {self.timeout + self.grace_s:g} s "
                                                        f"after it started (time limit {self.timeout:g} s); cancelled, {what}"))
                        progress = time.monotonic()
                    stall = 2 * (self.timeout + self.grace_s) + 60.0
                    if futs and now - progress > stall:  # nothing started or finished for that long: give up on them
                        for f in list(futs):
                            f.cancel()
                            on_result(futs.pop(f), failure(objective, f"EvaluationTimeout: no task started or finished on the "
                                                                      f"cluster for {stall:g} s; cancelled"))
        except BaseException:
            for f in futs:
                f.cancel()
            raise
        finally:
            stop.set()

    def close(self) -> None:
        if self._own:
            self.client.close()


def make_backend(workers=None, scheduler=None, timeout=None, grace_s=None):
    if scheduler is not None:
        if workers is not None:
            raise TuningError("give either --workers or --scheduler, not both")
        return DaskBackend(scheduler, timeout, grace_s)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 0:
        raise TuningError(f"--workers must be >= 0, got {workers}")
    return SerialBackend(timeout) if workers == 0 else ProcessBackend(workers, timeout, grace_s)


# ====================================================================== files
