"""Robustness screen of tuning candidates (how results/tuning/robustness_screen.csv was made).

Walk every candidate of one or more ``walker tune`` runs whose tuning cost is below a bound, for a
given duration from a given initial speed (plus optional scenario overrides), two at a time, and
print one JSON line per walk::

    python results/tuning/screen_candidates.py --runs results/tuning/walking-multistart-15s \
        results/tuning/walking-robust --below 1100 --duration 60 --start 1.3
    # then, on the survivors only (--only RUN:GEN:IDX ...): --duration 100; --start 1.15 and 1.45;
    # --duration 200; --duration 60 --set contact_solver=sap

The screen in the CSV ran these stages in that order, each on the survivors of the previous one.
"""
import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from walker.studies import walking as W
from walker.model.scenario import load_scenario


def walk(job):
    name, gen, idx, params, duration, start, extra = job
    ov = [f"{k}={v}" for k, v in params.items()] + [f"duration_s={duration}", f"initial_speed_m_s={start}"] + list(extra)
    res = W.simulate_walk(load_scenario(W.WalkScenario, None, ov))
    g = W.analyse_gait(res, 4.0)
    return {"run": name, "gen": gen, "idx": idx, "start": start, "fell": res.fell, "t": round(res.duration_s, 1),
            "speed": g["speed_m_s"], "cadence": g["cadence_steps_per_min"], "stance": g["stance_fraction"],
            "double_support": g["double_support_fraction"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", required=True, help="walker tune output folders")
    ap.add_argument("--below", type=float, default=1100.0, help="tuning-cost bound (1100: walked every start)")
    ap.add_argument("--only", nargs="*", default=None, help="RUN:GEN:IDX candidates to walk (default: all below the bound)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--start", type=float, default=1.3, help="initial forward speed [m/s]")
    ap.add_argument("--set", nargs="*", default=[], help="extra scenario overrides, e.g. contact_solver=sap")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    only = None if a.only is None else set(a.only)
    jobs = []
    for run in a.runs:
        name = Path(run).name
        for line in open(Path(run) / "evaluations.jsonl"):
            r = json.loads(line)
            tag = f"{name}:{r['generation']}:{r['index']}"
            # (a cost below 0 is the x_fall bug of the double-support run, fixed since: not a gait)
            if 0.0 <= r["cost"] < a.below and (only is None or tag in only):
                jobs.append((name, r["generation"], r["index"], r["params"], a.duration, a.start, a.set))
    with ProcessPoolExecutor(a.workers) as ex:
        for out in ex.map(walk, jobs):
            print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
