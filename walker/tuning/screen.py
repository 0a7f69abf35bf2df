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
the repository: rerun the tuning command of the run's ``run.json``).
"""
from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..model.scenario import load_scenario
from ..studies.gait_analysis import analyse_gait
from ..studies.walking import WalkScenario, simulate_walk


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
    ap.add_argument("--set", nargs="*", default=[], help="extra scenario overrides, e.g. contact_solver=sap")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    jobs = [(*c, a.duration, a.start, a.set) for c in candidates(a.runs, a.below, a.only)]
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
