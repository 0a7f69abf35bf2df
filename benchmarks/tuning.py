"""Tuning throughput: evaluations per hour with 1 and 2 local worker processes.

The same candidates (one CMA-ES generation of ``--candidates`` points drawn with a fixed
seed around the base scenario) are evaluated by :class:`walker.tuning.backends.ProcessBackend`
with 1 and then 2 workers, exactly as ``walker tune`` evaluates them (scenario → YAML →
spawned worker → diagram built there → simulation → cost)::

    python benchmarks/tuning.py --out benchmarks/results/tuning.json
    python benchmarks/tuning.py --objective walking --out benchmarks/results/tuning_walking.json
    nice -n 15 python benchmarks/tuning.py --objective walking --note "busy machine" ...  # a shared machine

The walking objective (paper eq. 22–23) starts from ``--param-set`` (default: the default set
of ``walker walk``) with 20-s walks (``duration_s=20``, the paper's; ``--set duration_s=…``
changes it), one generation of the paper's population (16). Its JSON adds
``paper_scale``: the wall hours a run of the paper's size (16 × 400 evaluations of 20-s walks,
128,000 simulated s) would take on 2 cores (2 workers) at the measured rate, with the
measured mix of falls (a fallen candidate stops early) and with every candidate walking 20 s.

Pool start-up (process spawn, imports, numba caches) is timed separately and kept out of
the rate: a tuning run starts its pool once (the warm-up walk of each worker is 0.2 s long).
The JSON records the controller and contact solver of the base scenario, the Drake version,
the process's niceness and the 1-min load average before and after (``--note``: free text,
e.g. that the machine was shared). ``parallel_efficiency`` =
(rate with 2 workers / rate with 1 worker) / 2; each rate is the best of ``--repeats``
measurements taken in alternating order.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


#: the paper's CMA-ES run: population 16, 400 generations, 20-s walks (Ramadan et al. 2022, Methods)
PAPER_POPULATION, PAPER_GENERATIONS, PAPER_WALK_S = 16, 400, 20.0


def paper_scale(duration_s: float, two: dict, one: dict) -> dict:
    """Wall hours of a paper-size run (16 × 400 walks of ``duration_s``) at the measured rates.

    ``hours_2_cores``: at the 2-worker rate with the measured mix of falls (a fallen candidate
    stops early, so this depends on how many fall); ``hours_2_cores_if_every_walk_is_full``: the
    paper's 128,000 simulated s at the 2-worker rate of simulated seconds per wall second.
    """
    n = PAPER_POPULATION * PAPER_GENERATIONS

    def sim_s(r):
        return [ft if ft is not None else duration_s for ft in r["fall_times_s"]]

    out = {"evaluations": n, "walk_s": duration_s, "simulated_s_if_every_walk_is_full": n * duration_s}
    for tag, r in (("2_cores", two), ("1_core", one)):
        sim_per_wall = float(np.sum(sim_s(r))) / r["wall_s"]  # simulated s per wall s, all workers together
        out[f"hours_{tag}"] = n / r["evals_per_hour"]
        out[f"hours_{tag}_if_every_walk_is_full"] = n * duration_s / sim_per_wall / 3600.0
        out[f"simulated_s_per_wall_s_{tag}"] = sim_per_wall
    out["fell_in_sample"] = f"{two['fell']} of {two['evaluations']}"
    return out


def candidates(objective, base, n: int, seed: int):
    """``n`` scenarios (YAML) of the first CMA-ES generation of ``walker tune`` with ``seed``."""
    from walker.model.scenario import dump_scenario
    from walker.tuning.run import ParameterSpace, _Setup, _new_state

    space = ParameterSpace.resolve(objective, base)
    state = _new_state(_Setup(objective, space, n, objective.default_sigma, seed))
    Z = np.array(state["es"].ask(), float)
    return space, [dump_scenario(space.scenario(z)) for z in Z]


def measure(objective, scenarios, workers: int, timeout: float, warmup=None) -> dict:
    from walker.tuning.backends import ProcessBackend, Task

    backend = ProcessBackend(workers, timeout=timeout)
    t0 = time.perf_counter()
    backend._start(objective)  # spawn + imports + one warm-up call per worker, out of the timing
    startup = time.perf_counter() - t0
    # one throw-away evaluation per worker: first-call costs (numba cache loads, Drake's first build);
    # ``warmup`` (default: the first candidate) is a short copy for the walking objective
    warm = [Task(0, -1 - k, warmup or scenarios[0]) for k in range(workers)]
    backend.run(objective, warm, lambda t, r: None)
    results = []
    t0 = time.perf_counter()
    backend.run(objective, [Task(1, i, s) for i, s in enumerate(scenarios)], lambda t, r: results.append(r))
    wall = time.perf_counter() - t0
    backend.close()
    return {"workers": workers, "wall_s": wall, "pool_startup_s": startup, "evaluations": len(results),
            "evals_per_hour": 3600.0 * len(results) / wall,
            "mean_eval_wall_s": float(np.mean([r["wall_s"] for r in results])),
            "failures": sum(1 for r in results if r["error"]),
            "fell": sum(1 for r in results if r["fell"]),
            "fall_times_s": [r["fall_time_s"] for r in results],
            "costs": [r["cost"] for r in results]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/tuning.json")
    ap.add_argument("--objective", default="reach", help="reach (1-s sinusoid, default), walking, or an objective by import path, e.g. "
                                                        "tests.tuning_objectives:QuadraticObjective (run from the repository root)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a base-scenario field")
    ap.add_argument("--candidates", type=int, default=None, help="default: 16 (the paper's population) for walking, else 24")
    ap.add_argument("--param-set", default=None, help="walking: the parameter set the candidates start from "
                                                     "(default: the default set of walker walk)")
    ap.add_argument("--repeats", type=int, default=2, help="measurements per worker count (best is reported)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--note", default=None, help="a note stored in the JSON (e.g. how busy the machine was)")
    args = ap.parse_args(argv)
    load_start = os.getloadavg() if hasattr(os, "getloadavg") else None
    niceness = os.nice(0) if hasattr(os, "nice") else None

    from walker.tuning.objectives import get_objective
    from walker.model.scenario import load_scenario

    obj = get_objective(args.objective)
    overrides = list(obj.default_overrides)
    if obj.name == "walking":
        from walker.studies.walking import DEFAULT_PARAM_SET, load_params_file

        overrides += [f"{k}={v}" for k, v in load_params_file(args.param_set or DEFAULT_PARAM_SET).items()]
        overrides.append(f"duration_s={PAPER_WALK_S}")
    overrides += args.set
    if args.candidates is None:
        args.candidates = PAPER_POPULATION if obj.name == "walking" else 24
    base = load_scenario(obj.schema, None, overrides)
    space, scenarios = candidates(obj, base, args.candidates, args.seed)
    warmup = None
    if obj.name == "walking":  # the first-call costs do not need a 20-s walk
        from walker.model.scenario import dump_scenario

        warmup = dump_scenario(load_scenario(obj.schema, scenarios[0], ["duration_s=0.2"]))
    runs = {1: [], 2: []}
    for rep in range(args.repeats):  # alternate the order: 1, 2, 2, 1, …
        for w in ((1, 2) if rep % 2 == 0 else (2, 1)):
            runs[w].append(measure(obj, scenarios, w, args.timeout, warmup))
    one, two = (max(runs[w], key=lambda r: r["evals_per_hour"]) for w in (1, 2))
    assert sorted(one["costs"]) == sorted(two["costs"]), "the same candidates must give the same costs"
    res = {
        "evals_per_hour_1_worker": one["evals_per_hour"],
        "evals_per_hour_2_workers": two["evals_per_hour"],
        "parallel_efficiency": two["evals_per_hour"] / one["evals_per_hour"] / 2.0,
        "objective": obj.name,
        "base_overrides": [o for o in overrides if not o.startswith("params.")],
        "param_set": (args.param_set or "default") if obj.name == "walking" else None,
        "params": space.names,
        "candidates": args.candidates,
        "repeats": args.repeats,
        "best_of_repeats": {"1_worker": {k: v for k, v in one.items() if k != "costs"},
                            "2_workers": {k: v for k, v in two.items() if k != "costs"}},
        "evals_per_hour_samples": {f"{w}_worker{'s' if w > 1 else ''}": [r["evals_per_hour"] for r in runs[w]] for w in runs},
        "machine": {"python": platform.python_version(), "processor": platform.machine(), "cpu_count": os.cpu_count(),
                    "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
                    "niceness": niceness,
                    # 1-min load averages before and after: on a shared machine the absolute rates are low,
                    # the 2-worker / 1-worker ratio of the same run is what compares
                    "load_average_1min_start_end": [load_start[0] if load_start else None,
                                                    os.getloadavg()[0] if hasattr(os, "getloadavg") else None]},
        "note": args.note,
    }
    if obj.name == "walking":
        res["paper_scale"] = paper_scale(base.duration_s, two, one)
        from walker.body.plant import drake_version

        res["drake_version"] = drake_version()
        res["contact_solver"] = base.contact_solver
        res["controller"] = base.controller
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({k: res[k] for k in ("evals_per_hour_1_worker", "evals_per_hour_2_workers", "parallel_efficiency",
                                          "paper_scale") if k in res}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
