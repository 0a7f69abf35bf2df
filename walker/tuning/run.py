"""CMA-ES tuning of the controller (paper "Parameters and tuning"), parallel and resumable.

::

    walker tune [--objective walking|reach|module:Class] [--scenario FILE] [--set KEY=VALUE ...]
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

The package: :mod:`~walker.tuning.space` (parameter paths, bounds, the normalised space),
:mod:`~walker.tuning.backends` (time-limited evaluation; serial, process and Dask backends), this
module (checkpointed CMA-ES loop, logs, history, plots), :mod:`~walker.tuning.objectives` (the
costs), :mod:`~walker.tuning.cli` (``walker tune``), :mod:`~walker.tuning.screen` (robustness screen).
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import pickle
import sys
import time
import warnings
from pathlib import Path
from typing import Callable

import cma
import numpy as np

from ..model.scenario import ScenarioError, dump_scenario, load_scenario
from ..studies.reporting import jsonable as _jsonable
from .objectives import Objective, objective_class, objective_spec
from .space import ParameterSpace, TuningError
from .backends import DEFAULT_TIMEOUT_S, ProcessBackend, Task, make_backend

DEFAULT_GENERATIONS = 100
DEFAULT_SIGMA = 0.2
DEFAULT_SEED = 1
PLOT_EVERY_S = 60.0  # convergence.png during a run (and always at its end)
CHECKPOINT_VERSION = 1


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
    import matplotlib  # lazy: matplotlib (heavy) only where the convergence plot is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after choosing the Agg backend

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
            "objective": objective_spec(o),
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
        cls = objective_class(objective)
    except KeyError as e:
        raise TuningError(e.args[0]) from None
    except (ImportError, TypeError) as e:
        raise TuningError(str(e)) from None
    if isinstance(cost, str) and cost.strip():  # stored YAML text
        return cls(load_scenario(cls.Config, cost)) if cls.Config else cls()
    overrides = list(cost or ())
    if overrides and cls.Config is None:
        raise TuningError(f"objective {cls.name or objective!r} has no cost options (--cost)")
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
        objective: a name in :data:`walker.tuning.objectives.OBJECTIVES`, the import path
            ``package.module:Class`` of another :class:`Objective` subclass, or an instance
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
        name = objective_spec(objective) if isinstance(objective, Objective) else objective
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
