"""Robustness screen of tuning candidates (how ``results/tuning/robustness_screen.csv`` was made).

Walk every candidate of one or more ``walker tune`` runs whose tuning cost is below a bound, for a
given duration from a given initial speed (plus optional scenario overrides), ``workers`` at a
time, and print one JSON line per walk::

    python -m walker.tuning.screen --runs runs/walking-multistart-15s runs/walking-robust \
        --below 1100 --duration 60 --start 1.3
    # then, on the survivors only (--only RUN:GEN:IDX ...): --duration 100; --start 1.15 and 1.45;
    # --duration 200; --duration 60 --set contact_solver=sap

The screen in the CSV ran these stages in that order, each on the survivors of the previous one.
The candidates come from each run's ``evaluations.jsonl`` (written by ``walker tune``, not kept in
the repository: rerun the tuning command of the run's ``run.json``). A candidate is the run's base
parameter set (the ``params`` and StepDur / double-support fields of ``run.json``'s base scenario;
the authors' defaults for a folder without ``run.json``) with its tuned values on top.

**Robustness stage** (``--robustness DIR``): ``walker robustness`` (:mod:`walker.studies.robustness`,
every check: long walk, starts, solvers, period, substeps, parameter perturbations, pushes) on the
``--top`` best candidates below the bound, one after the other, each with ``--workers`` processes,
into ``DIR/<run>-g<generation>-c<index>/`` (a killed screen resumes there); ``--set`` then sets
fields of the robustness scenario (e.g. ``push.onsets=2``), ``--quick`` is its smoke run. One
JSON line per candidate: ``all_passed``, the failed checks and the push thresholds::

    python -m walker.tuning.screen --runs /work/runs/robust10/push6 --robustness runs/screen --top 3
"""
from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

from ..model.scenario import load_scenario
from ..studies.gait_analysis import analyse_gait
from ..studies.robustness import QUICK, RobustnessScenario, run_robustness
from ..studies.walking import CONTROLLER_FIELDS, WalkScenario, simulate_walk


def candidates(runs, below: float, only=None) -> list[tuple]:
    """``(run name, generation, index, params)`` of every evaluation of the runs in ``runs`` (folders)
    with ``0 <= cost < below`` (and, if ``only`` is given, tagged ``RUN:GEN:IDX`` in it).

    A cost below 0 is the x_fall bug of the double-support run (fixed since): not a gait.
    """
    only = None if only is None else set(only)
    out = []
    for run in runs:
        name = Path(run).name
        with open(Path(run) / "evaluations.jsonl") as f:
            for line in f:
                r = json.loads(line)
                tag = f"{name}:{r['generation']}:{r['index']}"
                if 0.0 <= r["cost"] < below and (only is None or tag in only):
                    out.append((name, r["generation"], r["index"], r["params"]))
    return out


def base_overrides(run) -> dict:
    """The dotted overrides (``params.X``, StepDur, double support) of a run's base parameter set,
    from its ``run.json`` (empty without one: the authors' defaults)."""
    path = Path(run) / "run.json"
    if not path.exists():
        return {}
    base = yaml.safe_load(json.loads(path.read_text()).get("base_scenario") or "") or {}
    out = {f"params.{k}": v for k, v in (base.get("params") or {}).items()}
    out.update({k: base[k] for k in CONTROLLER_FIELDS if k in base})
    return out


def best(cands: list, top: int) -> list:
    """The ``top`` candidates of ``candidates(...)`` with the lowest cost (``cands`` items carry the cost last)."""
    return sorted(cands, key=lambda c: c[-1])[:top]


def robustness(job) -> dict:
    """The robustness stage of one candidate: ``job = (run, generation, index, params, cost, out_dir, overrides,
    workers)``; returns the JSON line."""
    name, gen, idx, params, cost, out_dir, extra, workers = job
    ov = [f"walk.{k}={v}" for k, v in params.items()] + list(extra)
    scn = load_scenario(RobustnessScenario, None, ov)
    out = Path(out_dir) / f"{name}-g{gen}-c{idx}"
    s = run_robustness(scn, out, workers=workers, resume=(out / "scenario.yaml").exists())
    push = {c["name"].removeprefix("push_"): c.get("min_force_survived_N") for c in s["checks"] if c["name"].startswith("push_")}
    return {"run": name, "gen": gen, "idx": idx, "cost": cost, "all_passed": s["all_passed"],
            "failed": [c["name"] for c in s["checks"] if not c["passed"]], "push_min_N": push, "out": str(out)}


def walk(job) -> dict:
    """One screen walk: ``job = (run, generation, index, params, duration, start speed, overrides)``."""
    name, gen, idx, params, duration, start, extra = job
    ov = [f"{k}={v}" for k, v in params.items()] + [f"duration_s={duration}", f"initial_speed_m_s={start}"] + list(extra)
    res = simulate_walk(load_scenario(WalkScenario, None, ov))
    g = analyse_gait(res, min(4.0, 0.5 * res.duration_s))
    return {"run": name, "gen": gen, "idx": idx, "start": start, "fell": res.fell, "t": round(res.duration_s, 1),
            "speed": g["speed_m_s"], "cadence": g["cadence_steps_per_min"], "stance": g["stance_fraction"],
            "double_support": g["double_support_fraction"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m walker.tuning.screen", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", required=True, help="walker tune output folders")
    ap.add_argument("--below", type=float, default=1100.0, help="tuning-cost bound (1100: walked every start)")
    ap.add_argument("--only", nargs="*", default=None, help="RUN:GEN:IDX candidates to walk (default: all below the bound)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--start", type=float, default=1.3, help="initial forward speed [m/s]")
    ap.add_argument("--set", nargs="*", default=[], help="extra scenario overrides, e.g. contact_solver=sap (with "
                                                            "--robustness: fields of the robustness scenario)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--robustness", metavar="DIR", help="run walker robustness on the --top best candidates into DIR")
    ap.add_argument("--top", type=int, default=3, help="candidates of the robustness stage (lowest tuning cost first)")
    ap.add_argument("--quick", action="store_true", help="robustness stage: the smoke run of walker robustness --quick")
    a = ap.parse_args(argv)
    if not 1 <= a.workers <= 8:
        ap.error(f"--workers = {a.workers} is out of range: allowed [1, 8]")
    bases = {Path(r).name: base_overrides(r) for r in a.runs}
    if a.robustness:
        if a.top < 1:
            ap.error(f"--top = {a.top} is out of range: allowed >= 1")
        costs = {}
        for run in a.runs:
            with open(Path(run) / "evaluations.jsonl") as f:
                for line in f:
                    r = json.loads(line)
                    costs[(Path(run).name, r["generation"], r["index"])] = r["cost"]
        cands = [(*c, costs[c[:3]]) for c in candidates(a.runs, a.below, a.only)]
        extra = (QUICK if a.quick else []) + list(a.set)
        for c in best(cands, a.top):
            print(json.dumps(robustness((c[0], c[1], c[2], {**bases[c[0]], **c[3]}, c[4], a.robustness, extra, a.workers))),
                  flush=True)
        return 0
    jobs = [(name, gen, idx, {**bases[name], **params}, a.duration, a.start, a.set)
            for name, gen, idx, params in candidates(a.runs, a.below, a.only)]
    if a.workers <= 1:
        for out in map(walk, jobs):
            print(json.dumps(out), flush=True)
    else:
        with ProcessPoolExecutor(a.workers) as ex:
            for out in ex.map(walk, jobs):
                print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
