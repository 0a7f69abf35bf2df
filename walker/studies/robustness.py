"""``walker robustness``: the basin of the walking gait, measured as a list of pass/fail checks.

Checks (issue 10; each a ``{name, passed, …numbers}`` entry of ``summary.json``):

* ``long_walk_1000s``: 1000 s from the spec's start (MODEL_SPEC §2.9) without a fall (the default
  ground is a half-space: no edge).
* ``initial_speed_<v>``: 60 s from the spec's start with the forward trunk speed replaced by
  v = 1.0, 1.15, 1.45, 1.6 m/s (spec 1.3).
* ``contact_solver_<name>``: 60 s with each discrete contact solver the installed Drake offers
  (Drake 1.51: tamsi, sap, similar, lagged; TAMSI is gone from Drake ≥ 1.58).
* ``period_0.5ms``: 60 s with the plant and every block at 0.5 ms (default 1 ms).
* ``muscle_substeps_2``: 60 s with 2 SDIRK2 muscle substeps per period (default 1).
* ``parameter_perturbations``: of ``perturbations`` = 20 draws, each multiplying every controller
  parameter (the 53 of §4.3 and the set's StepDur and double-support window) by an independent
  uniform factor in [1 − ε, 1 + ε], ε = 1 %, the fraction that walks 60 s; passes at
  ≥ ``perturbation_pass_fraction`` = 0.9. Why 0.9: a 1 % change is below what separates two
  CMA-ES candidates or two rounding conventions, so a gait whose basin is wider than that should
  keep nearly all of them; 18 of 20 leaves room for a marginal draw (with a true rate of 0.95 a
  run passes with probability 0.92) while a basin that loses one draw in four fails.
* ``push_<direction>``: the push study of :mod:`walker.studies.push` (the paper's protocol at
  ``push_onsets`` heel strikes); passes when the minimum over onsets reaches the paper's force.

"Walks" = no stop condition of MODEL_SPEC §2.8 and no simulation error for the whole duration.
Every finished check is appended to ``checks.jsonl`` at once (push protocols to
``push_protocols.jsonl``); ``--resume`` skips what is there, so a killed run loses only the
checks in progress. ``--quick`` is a smoke run: 2-s walks, 1 speed, 2 perturbations, 1 onset,
forces 50 and 100 N only.
"""
import concurrent.futures as cf
import copy
import dataclasses
import json
import multiprocessing as mp
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..body.plant import CONTACT_SOLVERS, available_contact_solvers, drake_version
from ..model.scenario import ScenarioError, dump_scenario, field, validate
from .push import PAPER_N, PushScenario, _job, cli_scenario, plot_push, write_trials_csv
from .push import summarize as push_summary
from .reporting import jsonable
from .walking import CONTROLLER_FIELDS, WalkScenario, simulate_walk

#: the contact solvers walker knows (:data:`walker.body.plant.CONTACT_SOLVERS`)
SOLVERS = CONTACT_SOLVERS


@dataclass
class RobustnessScenario:
    """Scenario of ``walker robustness`` (every field bounded; see the module docstring)."""

    walk: WalkScenario = field(WalkScenario(), doc="the base walking model (duration_s is not used)")
    long_walk_s: float = field(1000.0, range=(1.0, 7200.0), doc="duration of the long walk")
    check_s: float = field(60.0, range=(1.0, 3600.0), doc="duration of every other walking check")
    initial_speeds_m_s: list[float] = field([1.0, 1.15, 1.45, 1.6], range=(0.0, 2.5), doc="initial forward speeds")
    solvers: list[str] = field([], choices=SOLVERS, doc="contact solvers to check (empty: every one the installed Drake has)")
    short_period_s: float = field(5e-4, range=(5e-4, 2e-3), doc="the period of the period check")
    muscle_substeps: int = field(2, range=(1, 100), doc="muscle substeps of the substep check")
    perturbations: int = field(20, range=(0, 1000), doc="random parameter perturbations")
    perturbation_size: float = field(0.01, range=(0.0, 0.5), doc="relative half-width of each factor")
    perturbation_pass_fraction: float = field(0.9, range=(0.0, 1.0), doc="fraction of perturbations that must walk")
    seed: int = field(10, range=(0, 2**31 - 1), doc="random seed of the perturbations")
    push: PushScenario = field(PushScenario(), doc="the push study (its walk is replaced by this scenario's walk)")
    push_checks: bool = field(True, doc="run the push study")
    log_period_s: float = field(0.05, range=(1e-3, 0.05), doc="sampling of the walking checks' logs")

    def check(self):
        r = self.log_period_s / self.walk.period_s
        if abs(r - round(r)) > 1e-9:
            raise ScenarioError(f"log_period_s = {self.log_period_s} must be a whole multiple of walk.period_s")
        r = self.log_period_s / self.short_period_s
        if abs(r - round(r)) > 1e-9:
            raise ScenarioError(f"log_period_s = {self.log_period_s} must be a whole multiple of short_period_s")


def perturbed(walk: WalkScenario, rng: np.random.Generator, size: float) -> tuple:
    """A copy of ``walk`` with every controller parameter times U(1 − size, 1 + size); ``(scenario, factors)``."""
    s = copy.deepcopy(walk)
    names = [f.name for f in dataclasses.fields(s.params)]
    factors = {}
    for n in names:
        factors[f"params.{n}"] = float(rng.uniform(1 - size, 1 + size))
        setattr(s.params, n, getattr(s.params, n) * factors[f"params.{n}"])
    for n in CONTROLLER_FIELDS:
        factors[n] = float(rng.uniform(1 - size, 1 + size))
        setattr(s, n, getattr(s, n) * factors[n])
    validate(s)  # a factor may push a parameter out of its range: say so rather than run it
    return s, factors


def walk_jobs(scn: RobustnessScenario) -> list:
    """``[(name, WalkScenario, extra)]`` of every walking check."""
    def variant(duration, **kw):
        s = copy.deepcopy(scn.walk)
        s.duration_s = duration
        s.log_period_s = scn.log_period_s
        for k, v in kw.items():
            setattr(s, k, v)
        return s

    jobs = [("long_walk_1000s" if scn.long_walk_s == 1000.0 else f"long_walk_{scn.long_walk_s:g}s", variant(scn.long_walk_s), {})]
    for v in scn.initial_speeds_m_s:
        jobs.append((f"initial_speed_{v:g}", variant(scn.check_s, initial_speed_m_s=float(v)), {"initial_speed_m_s": v}))
    for solver in scn.solvers or available_contact_solvers():
        jobs.append((f"contact_solver_{solver}", variant(scn.check_s, contact_solver=solver), {"contact_solver": solver}))
    jobs.append((f"period_{1e3 * scn.short_period_s:g}ms", variant(scn.check_s, period_s=scn.short_period_s),
                 {"period_s": scn.short_period_s}))
    jobs.append((f"muscle_substeps_{scn.muscle_substeps}", variant(scn.check_s, muscle_substeps=scn.muscle_substeps),
                 {"muscle_substeps": scn.muscle_substeps}))
    rng = np.random.default_rng(scn.seed)
    for i in range(scn.perturbations):
        name = f"perturbation_{i + 1:02d}"
        try:
            s, factors = perturbed(variant(scn.check_s), rng, scn.perturbation_size)
            jobs.append((name, s, {"max_relative_change": max(abs(f - 1) for f in factors.values())}))
        except ScenarioError as e:  # a factor took a parameter out of its range: a failed draw, said so
            jobs.append((name, None, {"error": f"perturbed parameters out of range: {e}"}))
    return jobs


def run_walk_check(name: str, walk: WalkScenario, extra: dict) -> dict:
    """One walking check: simulate, keep the numbers, drop the logs."""
    wall0 = _time.perf_counter()
    if walk is None:
        return {"name": name, "passed": False, "wall_s": 0.0, **extra}
    try:
        r = simulate_walk(walk)
    except Exception as e:  # noqa: BLE001 - a check that cannot run is a failed check with its reason
        return {"name": name, "passed": False, "error": f"{type(e).__name__}: {e}", "wall_s": _time.perf_counter() - wall0, **extra}
    t, x = r.t, r.plant_state
    iq = r.trunk_positions_start
    speed = None
    if len(t) > 2 and r.duration_s > 10.0:  # over the last 10 s of the run (Drake world x, y)
        i0 = int(np.searchsorted(t, t[-1] - 10.0))
        d = x[-1, iq + 4: iq + 6] - x[i0, iq + 4: iq + 6]
        speed = float(np.hypot(*d) / (t[-1] - t[i0]))
    walked = not r.fell and r.duration_s >= walk.duration_s - 1e-6
    return {"name": name, "passed": bool(walked), "duration_s": walk.duration_s, "walked_s": r.duration_s,
            "fell": r.fell, "fall_time_s": r.fall_time_s, "fall_reason": r.fall_reason, "stop_reason": r.stop_reason,
            "distance_m": r.distance_m, "mean_speed_m_s": r.distance_m / max(r.duration_s, 1e-9),
            "speed_last_10s_m_s": speed, "wall_s": _time.perf_counter() - wall0,
            "realtime_factor": r.duration_s / max(r.wall_s, 1e-9), **extra}


def run_push_job(scn_yaml: str, k: int, direction: str) -> dict:
    return _job(scn_yaml, k, direction)


def push_scenario(scn: RobustnessScenario) -> PushScenario:
    p = copy.deepcopy(scn.push)
    p.walk = copy.deepcopy(scn.walk)
    return p


def _read_jsonl(path: Path) -> list:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill
            pass
    return out


def _append(path: Path, record: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(jsonable(record)) + "\n")
        f.flush()


def summarize(scn: RobustnessScenario, walks: list, protocols: list) -> dict:
    checks = [c for c in walks if not c["name"].startswith("perturbation_")]
    pert = [c for c in walks if c["name"].startswith("perturbation_")]
    if scn.perturbations and len(pert) == scn.perturbations:  # else pending
        frac = sum(c["passed"] for c in pert) / max(len(pert), 1)
        checks.append({"name": "parameter_perturbations", "passed": bool(len(pert) == scn.perturbations
                                                                          and frac >= scn.perturbation_pass_fraction),
                       "fraction_walked": frac, "n": len(pert), "threshold": scn.perturbation_pass_fraction,
                       "size": scn.perturbation_size,
                       "falls": [{"name": c["name"], "fall_time_s": c.get("fall_time_s")} for c in pert if not c["passed"]]})
    push = None
    if scn.push_checks:
        ps = push_scenario(scn)
        push = push_summary(ps, protocols)
        for d in ps.directions:
            v = push["max_force_survived_N"].get(d)
            n = len([p for p in protocols if p.get("direction") == d and "error" not in p])
            checks.append({"name": f"push_{d}", "passed": bool(v is not None and n == ps.onsets and v >= PAPER_N[d]),
                           "min_force_survived_N": v, "median_force_survived_N": push["median_force_survived_N"].get(d),
                           "paper_N": PAPER_N[d], "onsets": n})
    return {"checks": checks, "all_passed": bool(checks and all(c["passed"] for c in checks)), "push": push}


def _write_summary(scn, out: Path, walks: list, protocols: list, all_names: list, ps, info: dict, final: bool) -> dict:
    """``summary.json`` (and ``push/``) of the checks finished so far; ``complete`` says whether all are."""
    order = {n: i for i, n in enumerate(all_names)}
    walks = sorted(walks, key=lambda c: order.get(c["name"], 1e9))
    protocols = sorted(protocols, key=lambda p: (p["onset"], ps.directions.index(p["direction"])))
    s = summarize(scn, walks, protocols)
    done = {c["name"] for c in walks}
    pending = [n for n in all_names if n not in done]
    n_push = ps.onsets * len(ps.directions) if scn.push_checks else 0
    s["complete"] = not pending and len(protocols) >= n_push
    s["pending"] = pending + ([f"{n_push - len(protocols)} push protocols"] if len(protocols) < n_push else [])
    if not s["complete"]:
        s["all_passed"] = False
    s.update(info)
    push = s.pop("push")
    (out / "summary.json").write_text(json.dumps(jsonable(s), indent=2))
    if push is not None and protocols:
        pdir = out / "push"
        pdir.mkdir(exist_ok=True)
        (pdir / "summary.json").write_text(json.dumps(jsonable(push), indent=2))
        write_trials_csv(pdir / "trials.csv", protocols)
        if final:
            for d in ps.directions:
                pp = [p for p in protocols if "error" not in p and p["direction"] == d]
                if pp:
                    plot_push(pdir / f"push_{d}.png", min(pp, key=lambda p: p["max_force_survived_N"]), PAPER_N[d], ps.pulse_s)
    return s


def run_robustness(scn: RobustnessScenario, out_dir, *, workers: int = 2, resume: bool = False, log=sys.stderr) -> dict:
    """Run every check (in ``workers`` processes), appending each result as it finishes; write ``summary.json``."""
    drake = drake_version()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.yaml"
    text = dump_scenario(scn)
    if resume and scen_path.exists() and scen_path.read_text() != text:
        raise ScenarioError(f"--resume: the scenario differs from {scen_path}; use another --out or the same settings")
    if not resume:
        for f in ("checks.jsonl", "push_protocols.jsonl"):
            (out / f).unlink(missing_ok=True)
    scen_path.write_text(text)
    wall0 = _time.perf_counter()
    walks = _read_jsonl(out / "checks.jsonl")
    protocols = _read_jsonl(out / "push_protocols.jsonl")
    done = {c["name"] for c in walks}
    done_push = {(p["onset"] - 1, p["direction"]) for p in protocols}
    jobs = [j for j in walk_jobs(scn) if j[0] not in done]
    ps = push_scenario(scn)
    push_jobs = [] if not scn.push_checks else [(k, d) for k in range(ps.onsets) for d in ps.directions if (k, d) not in done_push]
    n_total = len(jobs) + len(push_jobs) + len(done) + len(done_push)
    if done or done_push:
        log.write(f"resume: {len(done) + len(done_push)} of {n_total} jobs done\n")

    def note(kind, r):
        n = len(walks) + len(protocols)
        if kind == "walk":
            what = "walked" if r["passed"] else (f"fell at {r.get('fall_time_s')} s" if r.get("fell") else r.get("error") or r.get("stop_reason"))
            log.write(f"[{n}/{n_total}] {r['name']}: {what} ({r.get('wall_s', 0):.0f} s wall)\n")
        else:
            log.write(f"[{n}/{n_total}] push onset {r['onset']} {r['direction']}: "
                      f"{r.get('max_force_survived_N', r.get('error'))} N survived\n")
        log.flush()

    ps_yaml = dump_scenario(ps)
    all_names = [j[0] for j in walk_jobs(scn)]

    def extra_info():
        return {"drake": drake, "python": sys.version.split()[0], "contact_solver_default": scn.walk.contact_solver,
                "wall_s_this_run": _time.perf_counter() - wall0, "workers": workers}

    def written(kind, r):
        (walks if kind == "walk" else protocols).append(r)
        _append(out / ("checks.jsonl" if kind == "walk" else "push_protocols.jsonl"), r)
        note(kind, r)
        _write_summary(scn, out, walks, protocols, all_names, ps, extra_info(), final=False)

    if workers <= 1:
        for k, d in push_jobs:
            written("push", run_push_job(ps_yaml, k, d))
        for name, w, extra in jobs:
            written("walk", run_walk_check(name, w, extra))
    else:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
            # the longest first, then the pushes, then the 60-s checks
            futs = {ex.submit(run_walk_check, *j): "walk" for j in jobs[:1]}
            futs.update({ex.submit(run_push_job, ps_yaml, k, d): "push" for k, d in push_jobs})
            futs.update({ex.submit(run_walk_check, *j): "walk" for j in jobs[1:]})
            for f in cf.as_completed(futs):
                written(futs[f], f.result())
    return _write_summary(scn, out, walks, protocols, all_names, ps, extra_info(), final=True)


QUICK = ["long_walk_s=2", "check_s=2", "initial_speeds_m_s=[1.15]", "perturbations=2", "push.onsets=1",
         "push.forces_N=[50, 100]", "push.walk_in_s=2", "push.survive_s=1", "push.directions=[lateral]"]


def run_cli(args) -> int:
    args.set = (QUICK if args.quick else []) + list(args.set or [])
    scn = cli_scenario(args, "robustness", RobustnessScenario)
    if scn is None:
        return 2
    out = Path(args.out or ("runs/robustness-quick" if args.quick else "runs/robustness"))
    try:
        s = run_robustness(scn, out, workers=args.workers, resume=args.resume)
    except ScenarioError as e:
        print(f"walker robustness: {e}", file=sys.stderr)
        return 2
    print(json.dumps(jsonable({"all_passed": s["all_passed"],
                               "checks": [{k: c.get(k) for k in ("name", "passed", "fall_time_s", "fraction_walked",
                                                                  "min_force_survived_N", "paper_N") if c.get(k) is not None
                                           or k in ("name", "passed")} for c in s["checks"]]}), indent=1))
    print(f"wrote {out}/", file=sys.stderr)
    return 0 if s["all_passed"] else 1
