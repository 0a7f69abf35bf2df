"""Fixed-force push screens of the issue-10 yaw options against the default set (summary.json of this folder).

usage (from the repository root):
    python results/push/balance-frame/screen.py OUT.json NAME=RUN_DIR [NAME=RUN_DIR ...]
RUN_DIR: a ``walker push --set "forces_N=[100, 150]" ...`` output folder (its trials.csv). The default set's
outcome at each (onset, direction, force) comes from the protocol trials of ``results/push/drake-1.51-sap``
(50-N coarse steps: a force of 100 / 150 N was tried there whenever the threshold reached the force below it;
a force that was not tried lies above the first failed coarse step and counts as a fall).
"""
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def default_outcomes():
    rows = list(csv.DictReader(open(ROOT / "results/push/drake-1.51-sap/trials.csv")))
    out = {}
    for r in rows:
        out[(int(r["onset"]), r["direction"], float(r["force_N"]))] = r["survived"] == "True"
    return out


def screen(run_dir, ref):
    rows = list(csv.DictReader(open(Path(run_dir) / "trials.csv")))
    trials, same, better, worse = [], 0, 0, 0
    for r in rows:
        key = (int(r["onset"]), r["direction"], float(r["force_N"]))
        ok = r["survived"] == "True"
        d = ref.get(key, False)
        same += ok == d
        better += ok and not d
        worse += d and not ok
        trials.append({"onset": key[0], "onset_time_s": float(r["onset_time_s"]), "direction": key[1], "force_N": key[2],
                       "survived": ok, "default_survived": d,
                       "fall_after_onset_s": float(r["fall_after_onset_s"]) if r["fall_after_onset_s"] else None})
    return {"n_trials": len(rows), "survived": sum(t["survived"] for t in trials),
            "default_survived": sum(t["default_survived"] for t in trials), "better_than_default": better,
            "worse_than_default": worse, "trials": trials}


if __name__ == "__main__":
    ref = default_outcomes()
    out = {"note": __doc__.strip().splitlines()[0], "screens": {}}
    for arg in sys.argv[2:]:
        name, run = arg.split("=", 1)
        out["screens"][name] = screen(run, ref)
    Path(sys.argv[1]).write_text(json.dumps(out, indent=1))
    for k, v in out["screens"].items():
        print(k, {kk: vv for kk, vv in v.items() if kk != "trials"})
