"""CMA-ES tuning of the controller (paper "Parameters and tuning"), parallel and resumable.

::

    walker tune [--objective walking|reach|quadratic] [--scenario FILE] [--set KEY=VALUE ...]
                [--params NAME ...] [--bound NAME=LO,HI ...] [--cost KEY=VALUE ...]
                [--generations N] [--popsize P] [--sigma S] [--seed K]
                [--workers W | --scheduler tcp://HOST:8786] [--timeout S]
                [--out DIR] [--resume] [--list]

**Parameters.** The search vector is a named subset of the float fields of the objective's
scenario schema: dotted names (``params.G_GLU``, ``sinusoid.frequency_hz``, ``gains[3]`` for an
element of a float list), any nested dataclass field (all bounded float fields under it), or a
group of the objective (``Objective.groups``, e.g. ``stance_reflexes``, ``balance``). Each has
bounds ``[lo, hi]``: the field's ``range`` metadata, the objective's ``default_bounds``, or
``--bound NAME=LO,HI`` (inside the field's range). CMA-ES runs in the normalised space
``z = (x - lo) / (hi - lo) ∈ [0, 1]^n`` with cma's ``bounds`` option (``BoundTransform``),
starting at the base scenario's values; ``--sigma`` is in that normalised space.

**Evaluation.** Each candidate travels to a worker as the YAML text of its scenario
(``dump_scenario``; floats round-trip exactly, and no class needs to pickle); the worker loads
and checks it and builds its own diagram (diagrams do not pickle): :class:`ProcessBackend`
(``--workers W``, spawned processes, default), :class:`DaskBackend` (``--scheduler ADDRESS``;
``pip install 'walker[dask]'``), :class:`SerialBackend` (``--workers 0``, in this process, no
isolation).
A candidate that raises, returns a non-finite cost, exceeds ``--timeout`` or kills its
worker gets ``objective.fail_cost`` (2c₀) and its error is logged; the run goes on (a dead
worker process: the pool is rebuilt, the candidates that were running with it are re-run one
at a time so that only the culprit is charged). The time limit is enforced inside the worker
(SIGALRM, or an asynchronous exception in a thread) and, for a worker stuck in C code, by
killing it ``grace`` seconds later.

**Nothing is lost.** Files in ``DIR``:

=====================  ===============================================================
``run.json``           the resolved settings (objective, cost config, base scenario,
                       parameters, bounds, popsize, sigma, seed)
``checkpoint.pkl``     written atomically after every ``ask`` and every ``tell``: the
                       pickled ``cma.CMAEvolutionStrategy``, its RNG state, the pending
                       candidates, all evaluated candidates and costs, the history
``evaluations.jsonl``  append-only, one line per evaluation keyed by (generation, index)
``history.csv``        generation, evaluations, best, median, sigma, best_so_far, failures
``best.yaml``          the full resolved scenario with the best parameters
                       (``load_scenario(schema, path)``); ``best.json`` its cost and values
``convergence.png``    cost and step size per generation; ``summary.json`` at the end
=====================  ===============================================================

``--resume`` continues from the checkpoint; a generation interrupted after some of its
evaluations re-uses those from ``evaluations.jsonl`` and evaluates only the missing
candidates. CMA draws from its own saved RNG state, so the same seed gives the same run,
interrupted or not, serial or parallel.

**On a cluster** (Dask distributed, same Python environment with ``walker`` on every node)::

    dask scheduler --host 0.0.0.0 --port 8786                  # one node
    dask worker tcp://HEAD:8786 --nworkers 16 --nthreads 1     # every node (processes: the
                                                               # Python blocks hold the GIL)
    walker tune --scheduler tcp://HEAD:8786 --popsize 32 --out runs/tune --resume

(A scheduler started with ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0`` fails a candidate
that kills its worker at once instead of after four dead workers.) The result feeds the
walking model directly: ``walker walk --params runs/tune/best.yaml``.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import io
import json
import math
import multiprocessing as mp
import os
import pickle
import re
import signal
import sys
import threading
import time
import traceback
import typing
from collections import deque
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from ..model.scenario import ScenarioError, dump_scenario, load_scenario, validate
from ..studies.reporting import jsonable as _jsonable
from .objectives import OBJECTIVES, EvalResult, Objective

DEFAULT_GENERATIONS = 100
DEFAULT_SIGMA = 0.2
DEFAULT_SEED = 1
DEFAULT_TIMEOUT_S = 600.0
DASK_CONNECT_TIMEOUT_S = 30.0
PLOT_EVERY_S = 60.0  # convergence.png during a run (and always at its end)
CHECKPOINT_VERSION = 1


class TuningError(ValueError):
    """Bad tuning settings: an unknown parameter, a bound outside a field's range, a resume mismatch…"""


# ====================================================================== parameter space
_PATH = re.compile(r"^[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*$")


def parse_path(name: str) -> list:
    """``"a.b[2].c"`` → ``["a", "b", 2, "c"]``."""
    if not _PATH.match(name):
        raise TuningError(f"{name!r} is not a parameter name (dotted field names, e.g. sinusoid.frequency_hz or gains[3])")
    return [int(t[1:-1]) if t.startswith("[") else t for t in re.findall(r"[A-Za-z_]\w*|\[\d+\]", name)]


def format_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (("." if out else "") + p)
    return out


def _is_list(tp) -> bool:
    return typing.get_origin(tp) in (list, typing.List)


def _node(schema, instance, parts):
    """(type, metadata, value) of the field at ``parts``; LookupError naming what exists."""
    tp, md, val = schema, {}, instance
    for i, p in enumerate(parts):
        here = format_path(parts[:i]) or schema.__name__
        if isinstance(p, str):
            if not dataclasses.is_dataclass(tp):
                raise LookupError(f"{here} has no fields")
            fields = {f.name: f for f in dataclasses.fields(tp)}
            if p not in fields:
                raise LookupError(f"{here} has no field {p!r}; its fields are {', '.join(fields)}")
            tp, md, val = typing.get_type_hints(tp)[p], dict(fields[p].metadata), getattr(val, p)
        else:
            if not _is_list(tp):
                raise LookupError(f"{here} is not a list")
            (tp,) = typing.get_args(tp) or (object,)
            if p >= len(val):
                raise LookupError(f"{here} has {len(val)} elements, no [{p}]")
            val = val[p]
    return tp, md, val


def _leaves(tp, md, val, parts):
    """Every float leaf (field or element of a float list) under a node: (parts, metadata, value)."""
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        for f in dataclasses.fields(tp):
            yield from _leaves(hints[f.name], dict(f.metadata), getattr(val, f.name), parts + [f.name])
    elif _is_list(tp) and typing.get_args(tp) == (float,):
        for i, v in enumerate(val):
            yield parts + [i], md, v
    elif tp is float:
        yield parts, md, val


def _set(obj, parts, value):
    """A copy of ``obj`` with the leaf at ``parts`` replaced (works for frozen dataclasses)."""
    head, rest = parts[0], parts[1:]
    if isinstance(head, int):
        out = list(obj)
        out[head] = _set(out[head], rest, value) if rest else value
        return out
    new = _set(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: new})


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One tuned scalar: dotted ``name``, bounds [lo, hi], value ``x0`` in the base scenario."""

    name: str
    lo: float
    hi: float
    x0: float

    def encode(self, x: float) -> float:
        return (x - self.lo) / (self.hi - self.lo)

    def decode(self, z: float) -> float:
        return float(self.lo + min(max(float(z), 0.0), 1.0) * (self.hi - self.lo))


class ParameterSpace:
    """The tuned parameters of a base scenario and the map ``z ∈ [0,1]^n`` ↔ scenario."""

    def __init__(self, base, parameters):
        self.base = base
        self.parameters = list(parameters)
        self._parts = [parse_path(p.name) for p in self.parameters]

    @property
    def names(self) -> list:
        return [p.name for p in self.parameters]

    @property
    def z0(self) -> np.ndarray:
        return np.array([p.encode(p.x0) for p in self.parameters])

    def values(self, z) -> dict:
        return {p.name: p.decode(zi) for p, zi in zip(self.parameters, z)}

    def scenario(self, z):
        scn = self.base
        for parts, p, zi in zip(self._parts, self.parameters, z):
            scn = _set(scn, parts, p.decode(zi))
        return scn

    @classmethod
    def resolve(cls, objective: Objective, base, names=None, bounds=None) -> "ParameterSpace":
        """Resolve ``names`` (fields, prefixes, groups) against ``objective.schema``.

        ``bounds``: ``{name: (lo, hi)}`` keyed by a leaf name or by a name given in ``names``.
        Raises :class:`TuningError` naming the parameter and the allowed range.
        """
        schema = objective.schema
        groups = dict(objective.groups)
        names = list(names) if names else list(objective.default_params)
        if not names:
            raise TuningError(f"objective {objective.name!r} has no default parameters: give --params")
        user = {k: _pair(k, v) for k, v in (bounds or {}).items()}
        defaults = dict(objective.default_bounds)
        chosen: dict[str, tuple] = {}  # leaf name -> (metadata, value, requested name)
        for name in names:
            targets, is_group = (groups[name], True) if name in groups else ((name,), False)
            found = 0
            for target in targets:
                parts = parse_path(target)
                try:
                    tp, md, val = _node(schema, base, parts)
                except LookupError as e:
                    what = f"group {name!r} of objective {objective.name!r} names {target!r}, but" if is_group else \
                        f"unknown parameter {name!r} for objective {objective.name!r}:"
                    raise TuningError(f"{what} {e}. Tunable: {_tunable_summary(objective, base)}") from None
                explicit_leaf = not is_group and not dataclasses.is_dataclass(tp) and not _is_list(tp)
                if explicit_leaf and tp is not float:
                    raise TuningError(f"parameter {name!r} is a {getattr(tp, '__name__', tp)} field: only float fields "
                                      f"(or elements of float lists) can be tuned")
                for lparts, lmd, lval in _leaves(tp, md, val, parts):
                    leaf = format_path(lparts)
                    has = "range" in lmd or leaf in user or name in user or leaf in defaults
                    if not has:
                        if explicit_leaf or (not is_group and _is_list(tp)):
                            raise TuningError(f"parameter {leaf!r} has no range in {schema.__name__}: give its bounds "
                                              f"with --bound {leaf}=LO,HI")
                        continue
                    chosen.setdefault(leaf, (lmd, lval, name))
                    found += 1
            if not found:
                raise TuningError(f"{name!r} selects no bounded float field of {schema.__name__}")
        for key in user:
            if key not in chosen and key not in names:
                raise TuningError(f"--bound {key}: {key!r} is not tuned (tuned: {', '.join(chosen)})")
        params = []
        for leaf, (md, x0, requested) in chosen.items():
            rng = md.get("range")
            if leaf in user or requested in user:
                lo, hi = user.get(leaf, user.get(requested))
                if rng is not None and (lo < rng[0] or hi > rng[1]):
                    raise TuningError(f"--bound {leaf}={lo:g},{hi:g} is outside the allowed range [{rng[0]:g}, {rng[1]:g}] of {leaf}")
            elif leaf in defaults:
                lo, hi = _pair(leaf, defaults[leaf])
            else:
                lo, hi = float(rng[0]), float(rng[1])
            if not lo < hi:
                raise TuningError(f"parameter {leaf!r}: empty bounds [{lo:g}, {hi:g}] (need lo < hi)")
            x0 = float(x0)
            if not lo <= x0 <= hi:
                raise TuningError(f"{leaf} = {x0:g} (the base scenario's value) is outside its bounds [{lo:g}, {hi:g}]: "
                                  f"change the scenario (--set {leaf}=...) or the bounds (--bound {leaf}=LO,HI)")
            params.append(Parameter(leaf, float(lo), float(hi), x0))
        return cls(base, params)


def _pair(name, v) -> tuple:
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        raise TuningError(f"bounds of {name!r} must be two numbers LO,HI, got {v!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise TuningError(f"bounds of {name!r} must be finite, got [{lo}, {hi}]")
    if not lo < hi:
        raise TuningError(f"bounds of {name!r}: need LO < HI, got [{lo:g}, {hi:g}]")
    return lo, hi


def tunable(objective: Objective, base) -> list:
    """Every bounded float leaf of the schema: (name, (lo, hi), value, doc)."""
    out = []
    for parts, md, val in _leaves(objective.schema, {}, base, []):
        if "range" in md:
            out.append((format_path(parts), md["range"], val, md.get("doc", "")))
    return out


def _tunable_summary(objective, base, limit=24) -> str:
    names = [t[0] for t in tunable(objective, base)]
    s = ", ".join(names[:limit]) + (f", … ({len(names)} in all)" if len(names) > limit else "")
    if objective.groups:
        s += "; groups: " + ", ".join(objective.groups)
    return s + "; `walker tune --list` shows them with their ranges"


# ====================================================================== evaluation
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
    import ctypes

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


def evaluate_task(objective: Objective, scenario, timeout=None) -> dict:
    """Evaluate one candidate (in a worker): never raises for the objective's faults.

    ``scenario``: YAML text of ``objective.schema`` (loaded and checked here) or an instance.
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
            r = objective.evaluate(scenario)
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
            on_result(t, evaluate_task(objective, t.scenario, self.timeout))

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
            inflight[self._ex.submit(evaluate_task, objective, t.scenario, self.timeout)] = (t, time.monotonic())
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
            import distributed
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
        return self.client.submit(evaluate_task, objective, t.scenario, self.timeout, key=key, pure=False)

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
def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    with contextlib.suppress(OSError):
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _atomic_write_text(path: Path, text: str) -> None:
    _atomic_write_bytes(path, text.encode())


class EvaluationLog:
    """``evaluations.jsonl``: one JSON object per line, appended and fsynced one by one."""

    def __init__(self, path: Path):
        self.path = Path(path)
        if self.path.exists():
            data = self.path.read_bytes()
            if data and not data.endswith(b"\n"):  # a line cut by a kill: drop it
                _atomic_write_bytes(self.path, data[: data.rfind(b"\n") + 1])
        self._f = open(self.path, "a")

    def read(self) -> list:
        out = []
        with open(self.path) as f:
            for line in f:
                line = line.strip()
                if line:
                    with contextlib.suppress(json.JSONDecodeError):
                        out.append(json.loads(line))
        return out

    def append(self, record: dict) -> None:
        self._f.write(json.dumps(record, allow_nan=False) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


HISTORY_COLUMNS = ("generation", "evaluations", "best", "median", "sigma", "best_so_far", "failures")


def write_history(path: Path, history: list) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(HISTORY_COLUMNS)
    for h in history:
        w.writerow([repr(h[c]) if isinstance(h[c], float) else h[c] for c in HISTORY_COLUMNS])
    _atomic_write_text(path, buf.getvalue())


def plot_convergence(path: Path, history: list, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = [h["generation"] for h in history]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for key, style in (("median", dict(color="0.6", lw=1)), ("best", dict(color="tab:blue", lw=1)),
                       ("best_so_far", dict(color="k", lw=1.6))):
        a.plot(g, [h[key] for h in history], label=key.replace("_", " "), **style)
    vals = [h["best_so_far"] for h in history]
    if vals and min(vals) > 0 and max(h["median"] for h in history) / min(vals) > 100:
        a.set_yscale("log")
    a.set_ylabel("cost")
    a.legend(fontsize=8)
    a.set_title(title)
    b.semilogy(g, [h["sigma"] for h in history], color="tab:red")
    b.set_ylabel("σ (normalised)")
    b.set_xlabel("generation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ====================================================================== the run
@dataclasses.dataclass
class TuneResult:
    out_dir: Path
    best_cost: float
    best_params: dict
    best_scenario: object
    best_key: tuple  # (generation, index)
    generations: int
    evaluations: int
    stop: dict
    history: list


@dataclasses.dataclass
class _Setup:
    objective: Objective
    space: ParameterSpace
    popsize: int
    sigma: float
    seed: int

    def to_json(self) -> dict:
        o = self.objective
        return {
            "objective": o.name,
            "objective_config": dump_scenario(o.config) if o.config is not None else None,
            "base_scenario": dump_scenario(self.space.base),
            "params": self.space.names,
            "bounds": {p.name: [p.lo, p.hi] for p in self.space.parameters},
            "x0": {p.name: p.x0 for p in self.space.parameters},
            "popsize": self.popsize,
            "sigma": self.sigma,
            "seed": self.seed,
        }


def _objective_instance(objective, cost):
    if isinstance(objective, Objective):
        if cost:
            raise TuningError("give the cost options in the Objective instance, not as --cost")
        return objective
    try:
        cls = OBJECTIVES[objective]
    except KeyError:
        raise TuningError(f"unknown objective {objective!r}: choose one of {', '.join(OBJECTIVES)}") from None
    if isinstance(cost, str) and cost.strip():  # stored YAML text
        return cls(load_scenario(cls.Config, cost)) if cls.Config else cls()
    overrides = list(cost or ())
    if overrides and cls.Config is None:
        raise TuningError(f"objective {objective!r} has no cost options (--cost)")
    try:
        return cls(load_scenario(cls.Config, None, overrides) if cls.Config else None)
    except ScenarioError as e:
        raise TuningError(f"--cost: {e}") from None


def _setup(objective, scenario, overrides, params, bounds, cost, popsize, sigma, seed) -> _Setup:
    obj = _objective_instance(objective, cost)
    schema = obj.schema
    if scenario is not None and dataclasses.is_dataclass(scenario) and not isinstance(scenario, type):
        if not isinstance(scenario, schema):
            raise TuningError(f"the scenario is a {type(scenario).__name__}, objective {obj.name!r} needs {schema.__name__}")
        if overrides:
            raise TuningError("overrides need a scenario file or YAML text, not a scenario instance")
        base = scenario
    else:
        ov = list(overrides or ())
        if scenario is None:
            ov = list(obj.default_overrides) + ov
        base = load_scenario(schema, scenario, ov)
    try:
        obj.check(base)
    except ValueError as e:
        raise TuningError(f"objective {obj.name!r}: {e}") from None
    space = ParameterSpace.resolve(obj, base, params, bounds)
    n = len(space.parameters)
    popsize = int(popsize) if popsize is not None else 4 + int(3 * math.log(n))
    if popsize < 2:
        raise TuningError(f"--popsize must be >= 2, got {popsize}")
    sigma = float(sigma) if sigma is not None else float(obj.default_sigma)
    if not 0 < sigma <= 1:
        raise TuningError(f"--sigma is a step in the normalised space [0, 1]: need 0 < sigma <= 1, got {sigma:g}")
    seed = int(seed) if seed is not None else DEFAULT_SEED
    if seed < 0:
        raise TuningError(f"--seed must be >= 0, got {seed}")
    return _Setup(obj, space, popsize, sigma, seed)


class _Randn:
    """cma's ``randn`` option: a standard-normal source whose state is pickled with the strategy.

    (The default, ``np.random.randn``, is a bound method of numpy's global RandomState: pickling
    the strategy pickles a *copy* of that RandomState, so a resumed run would draw differently.)
    """

    def __init__(self, seed: int):
        self.rs = np.random.RandomState(seed)

    def __call__(self, *shape):
        return self.rs.standard_normal(shape if shape else None)


@contextlib.contextmanager
def _cma_random(state: dict):
    """Run whatever cma draws from ``numpy.random`` directly on its own saved state
    (``state["rng"]``), independent of the objective's or anyone else's use of it."""
    saved = np.random.get_state()
    np.random.set_state(state["rng"])
    try:
        yield
    finally:
        state["rng"] = np.random.get_state()
        np.random.set_state(saved)


def _new_state(setup: _Setup) -> dict:
    import cma

    n = len(setup.space.parameters)
    state = {"version": CHECKPOINT_VERSION, "rng": np.random.RandomState(setup.seed).get_state(), "generation": 0,
             "candidates": None, "history": [], "evaluated": [], "best": None, "evaluations": 0, "stop": None}
    # tolfun off: a generation of equal costs (all failed, all fell at the same point) must not end
    # the run; 10 flat generations in a row (tolflatfitness) or a collapsed step (tolx) still do
    opts = {"bounds": [[0.0] * n, [1.0] * n], "popsize": setup.popsize, "seed": float("nan"), "verbose": -9,
            "randn": _Randn(setup.seed), "tolfun": 0, "tolflatfitness": 10}
    with _cma_random(state), _quiet_cma():
        state["es"] = cma.CMAEvolutionStrategy(list(setup.space.z0), setup.sigma, opts)
    return state


@contextlib.contextmanager
def _quiet_cma():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _save_checkpoint(out: Path, state: dict) -> None:
    _atomic_write_bytes(out / "checkpoint.pkl", pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))


def tune(out_dir, objective="walking", *, scenario=None, overrides=(), params=None, bounds=None, cost=None,
         generations=None, popsize=None, sigma=None, seed=None, workers=None, scheduler=None,
         timeout=DEFAULT_TIMEOUT_S, grace_s=None, resume=False, log=sys.stderr,
         on_evaluation: Callable[[dict], None] | None = None, plot=True) -> TuneResult:
    """Run (or, with ``resume``, continue) a CMA-ES tuning run in ``out_dir``.

    Args:
        objective: a name in :data:`walker.tuning.objectives.OBJECTIVES` or an :class:`Objective`
            (None on resume: the stored one).
        scenario: base scenario: a YAML file or text, a schema instance, or None (the schema
            defaults plus ``objective.default_overrides``); ``overrides``: ``"key=value"``.
        params: names, prefixes or groups to tune (default ``objective.default_params``).
        bounds: ``{name: (lo, hi)}``; cost: ``"key=value"`` options of ``objective.Config``.
        generations: total generations of the run (default 100; may be raised on resume).
        popsize, sigma (normalised; default ``objective.default_sigma``), seed: CMA-ES settings.
        workers / scheduler: local processes (0: in this process; default: CPU count) / a Dask
            scheduler address or ``distributed.Client``.
        timeout: per-evaluation time limit [s] (None or 0: none); grace_s: then how long
            before a stuck worker is killed.
        resume: continue the run in ``out_dir``; settings that are given must equal the stored ones.
        on_evaluation: called with every evaluation record after it is logged (a test hook:
            raising there interrupts the run as a kill would).

    Returns a :class:`TuneResult`; everything is also in ``out_dir`` (see the module docstring).
    """
    out = Path(out_dir)
    setup, generations = _resolve_run(out, resume, objective, scenario, overrides, params, bounds, cost, generations,
                                      popsize, sigma, seed)
    _check_writable(out)  # an unusable --out is a settings error, found before any worker starts
    backend = make_backend(workers, scheduler, timeout or None, grace_s)  # before any file: a bad scheduler leaves nothing
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise TuningError(f"--out {out}: cannot create it ({e.strerror or e})") from e
        settings = {**setup.to_json(), "generations": generations}
        _atomic_write_text(out / "run.json", json.dumps(settings, indent=2) + "\n")
        run = _Run(out, setup, backend, log, on_evaluation)
        run.loop(generations, plot)
        backend.close()
    except BaseException:
        backend.close() if not isinstance(backend, ProcessBackend) else backend._kill()
        raise
    finally:
        if "run" in locals():
            run.evlog.close()
    return run.finish(plot)


def _check_writable(out: Path) -> None:
    """TuningError unless ``out`` is (or can be created as) a writable folder; creates nothing."""
    p = out
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise TuningError(f"--out {out}: {p} is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise TuningError(f"--out {out}: {p} is not writable")


def _resolve_run(out: Path, resume, objective, scenario, overrides, params, bounds, cost, generations, popsize, sigma,
                 seed):
    """The run's settings: from the arguments, or on resume from ``run.json`` (given ones must agree)."""
    run_file = out / "run.json"
    stored = json.loads(run_file.read_text()) if run_file.exists() else None
    if stored is None and resume:
        raise TuningError(f"--resume: {out} holds no tuning run (no {run_file.name}); start one without --resume")
    if stored is None:
        setup = _setup(objective if objective is not None else "walking", scenario, overrides, params, bounds, cost,
                       popsize, sigma, seed)
        generations = DEFAULT_GENERATIONS if generations is None else int(generations)
    else:
        if not resume:
            raise TuningError(f"{out} already holds a tuning run: continue it with --resume or choose another --out")
        name = objective.name if isinstance(objective, Objective) else objective
        if name is not None and name != stored["objective"]:
            raise TuningError(f"--objective {name} differs from the run in {out} ({stored['objective']})")
        if not isinstance(objective, Objective):
            objective, cost = stored["objective"], cost or stored["objective_config"]
        setup = _setup(objective, scenario if scenario is not None else stored["base_scenario"], overrides,
                       params or stored["params"], {**stored["bounds"], **(bounds or {})}, cost,
                       stored["popsize"] if popsize is None else popsize, stored["sigma"] if sigma is None else sigma,
                       stored["seed"] if seed is None else seed)
        now = setup.to_json()
        diff = [k for k in now if now[k] != stored.get(k)]
        if diff:
            raise TuningError(f"these settings differ from the run in {out}: {', '.join(diff)}; drop them to resume, "
                              f"or start a new run with another --out")
        generations = int(stored.get("generations", DEFAULT_GENERATIONS) if generations is None else generations)
    if generations < 1:
        raise TuningError(f"--generations must be >= 1, got {generations}")
    return setup, generations


class _Run:
    """The generation loop: ask → checkpoint → evaluate (logged one by one) → tell → checkpoint."""

    def __init__(self, out: Path, setup: _Setup, backend, log, on_evaluation):
        self.out, self.setup, self.backend, self.log, self.on_evaluation = out, setup, backend, log, on_evaluation
        ckpt = out / "checkpoint.pkl"
        self.state = pickle.loads(ckpt.read_bytes()) if ckpt.exists() else _new_state(setup)
        self.evlog = EvaluationLog(out / "evaluations.jsonl")
        self.resumed = {}  # index -> record of the interrupted generation
        if self.state["candidates"] is not None:
            g = self.state["generation"] + 1
            for rec in self.evlog.read():
                if rec["generation"] == g:
                    self.resumed.setdefault(rec["index"], rec)
        self.announced = False
        self.plotted = time.monotonic()

    def loop(self, generations: int, plot: bool) -> None:
        st, sp = self.state, self.setup
        _say(self.log, f"walker tune: objective {sp.objective.name}, {len(sp.space.parameters)} parameters, popsize "
                       f"{sp.popsize}, seed {sp.seed}, {st['generation']}/{generations} generations done, output {self.out}")
        if st["stop"] is not None and set(st["stop"]) == {"generations"}:
            st["stop"] = None  # only the budget stopped it: a resume may raise --generations
        while st["stop"] is None:
            if st["generation"] >= generations:
                st["stop"] = {"generations": generations}
                _save_checkpoint(self.out, st)
                break
            self.generation(generations)
            if plot and time.monotonic() - self.plotted > PLOT_EVERY_S:
                plot_convergence(self.out / "convergence.png", st["history"], f"walker tune: {sp.objective.name}")
                self.plotted = time.monotonic()

    def generation(self, generations: int) -> None:
        st, space, obj = self.state, self.setup.space, self.setup.objective
        g = st["generation"] + 1
        if st["candidates"] is None:
            with _cma_random(st), _quiet_cma():
                st["candidates"] = np.array(st["es"].ask(), float)
            _save_checkpoint(self.out, st)
        Z = st["candidates"]
        records = {}
        for i, rec in self.resumed.items():
            if i < len(Z) and np.array_equal(np.array(rec["z"], float), Z[i]):
                records[i] = rec
            else:
                _say(self.log, f"walker tune: logged evaluation ({g}, {i}) does not match the checkpoint: evaluating it again")
        if records:
            _say(self.log, f"walker tune: generation {g}: {len(records)} of {len(Z)} evaluations taken from evaluations.jsonl")
        self.resumed = {}
        todo = [Task(g, i, dump_scenario(space.scenario(Z[i]))) for i in range(len(Z)) if i not in records]

        def on_result(task: Task, r: dict):
            z = Z[task.index]
            rec = {"generation": g, "index": task.index, "cost": r["cost"], "fell": r["fell"],
                   "fall_time_s": r["fall_time_s"], "error": r["error"], "params": space.values(z),
                   "z": [float(v) for v in z], "wall_s": r["wall_s"], "pid": r["pid"], "info": r["info"]}
            self.evlog.append(rec)
            records[task.index] = rec
            if r["error"]:
                _say(self.log, f"walker tune: generation {g} candidate {task.index} failed (cost {r['cost']:g}): "
                               f"{r['error'].strip().splitlines()[-1]}")
            if self.on_evaluation is not None:
                self.on_evaluation(rec)

        t0 = time.perf_counter()
        if todo:
            if not self.announced:
                _say(self.log, f"walker tune: evaluating on {self.backend.description}")
                self.announced = True
            self.backend.run(obj, todo, on_result)
        wall = time.perf_counter() - t0
        costs = [records[i]["cost"] for i in range(len(Z))]
        with _cma_random(st), _quiet_cma():
            st["es"].tell(list(Z), costs)
        st["evaluated"].append({"generation": g, "z": Z, "cost": np.array(costs)})
        st["evaluations"] += len(Z)
        i_best = int(np.argmin(costs))
        improved = st["best"] is None or costs[i_best] < st["best"]["cost"]
        if improved:
            st["best"] = {"generation": g, "index": i_best, "cost": costs[i_best], "z": Z[i_best].copy(),
                          "params": space.values(Z[i_best])}
        row = {"generation": g, "evaluations": st["evaluations"], "best": float(costs[i_best]),
               "median": float(np.median(costs)), "sigma": float(st["es"].sigma),
               "best_so_far": float(st["best"]["cost"]), "failures": sum(1 for r in records.values() if r["error"])}
        st["history"].append(row)
        st["generation"], st["candidates"] = g, None
        with _quiet_cma():
            stop = dict(st["es"].stop())
        if stop:
            st["stop"] = _jsonable(stop)
        _save_checkpoint(self.out, st)
        write_history(self.out / "history.csv", st["history"])
        if improved:
            _write_best(self.out, self.setup, st)
        rate = f"{len(todo) / wall:.2f}" if todo and wall > 0 else "-"
        _say(self.log, f"gen {g:4d}/{generations}  evals {st['evaluations']:6d}  best {row['best']:.6g}  "
                       f"median {row['median']:.6g}  sigma {row['sigma']:.3g}  {rate} evals/s  "
                       f"best-so-far {row['best_so_far']:.6g}" + (f"  failed {row['failures']}" if row["failures"] else ""))

    def finish(self, plot: bool) -> TuneResult:
        st, space, obj, out = self.state, self.setup.space, self.setup.objective, self.out
        best = st["best"]
        if best is None:
            raise TuningError("no generation finished")
        _write_best(out, self.setup, st)
        if plot:
            plot_convergence(out / "convergence.png", st["history"], f"walker tune: {obj.name}")
        es = st["es"]
        summary = {"objective": obj.name, "generations": st["generation"], "evaluations": st["evaluations"],
                   "stop": st["stop"], "best": {k: best[k] for k in ("generation", "index", "cost", "params")},
                   "distribution_mean": space.values(es.result.xfavorite), "sigma": float(es.sigma)}
        _atomic_write_text(out / "summary.json", json.dumps(_jsonable(summary), indent=2) + "\n")
        _say(self.log, f"walker tune: stopped ({', '.join(st['stop'])}); best cost {best['cost']:.6g} "
                       f"(generation {best['generation']}, candidate {best['index']}) → {out / 'best.yaml'}")
        return TuneResult(out, best["cost"], dict(best["params"]), space.scenario(best["z"]),
                          (best["generation"], best["index"]), st["generation"], st["evaluations"], dict(st["stop"]),
                          list(st["history"]))


def _write_best(out: Path, setup: _Setup, state: dict) -> None:
    best = state["best"]
    _atomic_write_text(out / "best.yaml", dump_scenario(setup.space.scenario(best["z"])))
    _atomic_write_text(out / "best.json", json.dumps(_jsonable(
        {"objective": setup.objective.name, "generation": best["generation"], "index": best["index"],
         "cost": best["cost"], "params": best["params"]}), indent=2) + "\n")


def _say(log, text: str) -> None:
    if log is not None:
        print(text, file=log, flush=True)


def read_evaluations(out_dir) -> list:
    """All records of ``out_dir/evaluations.jsonl`` (a cut last line is skipped)."""
    path = Path(out_dir) / "evaluations.jsonl"
    out = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            if line.strip():
                out.append(json.loads(line))
    return out


# ====================================================================== command line
def add_parser(subparsers) -> None:
    """Add ``walker tune`` to the ``walker`` command's subparsers."""
    import argparse

    p = subparsers.add_parser(
        "tune", help="CMA-ES tuning of the controller (paper eq. 22-23), parallel and resumable",
        description="CMA-ES tuning with the paper's cost (or a test objective). Every generation is checkpointed in "
                    "--out; --resume continues a killed run without repeating finished evaluations.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--objective", choices=tuple(OBJECTIVES), default=None, help="what to minimise (default: walking)")
    p.add_argument("--scenario", help="YAML base scenario of the objective's schema (default: its defaults)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a base-scenario field")
    p.add_argument("--params", nargs="+", metavar="NAME", help="fields, prefixes or groups to tune (default: the objective's)")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO,HI",
                   help="bounds of a parameter, or of every field of a group/prefix given in --params (default: its range)")
    p.add_argument("--cost", action="append", default=[], metavar="KEY=VALUE", help="cost option of the objective, e.g. speed_weight=10")
    p.add_argument("--generations", type=int, help=f"total generations (default {DEFAULT_GENERATIONS})")
    p.add_argument("--popsize", type=int, help="candidates per generation (default 4 + 3 ln n)")
    p.add_argument("--sigma", type=float, help="initial step in the normalised space [0, 1] (default: the objective's, "
                                               f"{DEFAULT_SIGMA} or 0.05 for walking)")
    p.add_argument("--seed", type=int, help=f"random seed (default {DEFAULT_SEED})")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, help="local worker processes (default: CPU count; 0 = in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://head:8786")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="per-evaluation time limit [s] (0: none)")
    p.add_argument("--out", help="output folder (default runs/tune-OBJECTIVE)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--list", action="store_true", help="list the objective's tunable parameters and groups, then exit")
    p.set_defaults(func=run_cli)


def _parse_bound(text: str):
    if "=" not in text:
        raise TuningError(f"--bound expects NAME=LO,HI, got {text!r}")
    name, raw = text.split("=", 1)
    parts = raw.replace(":", ",").split(",")
    if len(parts) != 2:
        raise TuningError(f"--bound {text}: expected two numbers LO,HI")
    try:
        return name.strip(), (float(parts[0]), float(parts[1]))
    except ValueError:
        raise TuningError(f"--bound {text}: LO and HI must be numbers") from None


def _list(objective_name: str, args) -> int:
    obj = _objective_instance(objective_name, args.cost)
    base = load_scenario(obj.schema, args.scenario, (list(obj.default_overrides) if args.scenario is None else []) + args.set)
    print(f"objective {obj.name}: {obj.description}\nscenario schema {obj.schema.__name__}; bounded float fields:")
    for name, rng, val, doc in tunable(obj, base):
        print(f"  {name:40s} [{rng[0]:g}, {rng[1]:g}]  value {val:g}" + (f"  -- {doc}" if doc else ""))
    if obj.groups:
        print("groups:")
        for gname, targets in obj.groups.items():
            print(f"  {gname:40s} {', '.join(targets)}")
    print(f"default --params: {' '.join(obj.default_params)}")
    if obj.Config is not None:
        print(f"cost options (--cost KEY=VALUE), {obj.Config.__name__}:")
        for f in dataclasses.fields(obj.Config):
            print(f"  {f.name:40s} {getattr(obj.config, f.name)!r}  {f.metadata.get('doc', '')}")
    return 0


def run_cli(args) -> int:
    name = args.objective
    try:
        if args.list:
            return _list(name or "walking", args)
        bounds = dict(_parse_bound(b) for b in args.bound)
        out = Path(args.out or f"runs/tune-{name or 'walking'}")
        res = tune(out, name if name is not None or args.resume else "walking", scenario=args.scenario,
                   overrides=args.set, params=args.params, bounds=bounds or None, cost=args.cost or None,
                   generations=args.generations, popsize=args.popsize, sigma=args.sigma, seed=args.seed,
                   workers=args.workers, scheduler=args.scheduler, timeout=args.timeout, resume=args.resume)
    except (TuningError, ScenarioError, ImportError) as e:
        print(f"walker tune: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nwalker tune: interrupted; continue with: walker tune --out {args.out or 'DIR'} --resume", file=sys.stderr)
        return 130
    print(json.dumps(_jsonable({"best_cost": res.best_cost, "best_params": res.best_params, "generations": res.generations,
                                "evaluations": res.evaluations, "stop": res.stop, "out": str(res.out_dir)}), indent=2))
    return 0


__all__ = ["tune", "TuneResult", "TuningError", "ParameterSpace", "Parameter", "parse_path", "tunable", "Task",
           "evaluate_task", "SerialBackend", "ProcessBackend", "DaskBackend", "make_backend", "EvaluationLog",
           "read_evaluations", "write_history", "plot_convergence", "add_parser", "run_cli", "DEFAULT_TIMEOUT_S"]
