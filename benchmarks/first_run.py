"""First run after a fresh install: wall and CPU time of ``walker walk --duration 2``, cold and warm.

A cold start is a fresh clone of this repository (no numba cache: numba caches next to the
sources, ``__pycache__/*.nbi``, ``*.nbc``, and ``NUMBA_CACHE_DIR`` is removed from the
environment), run with this interpreter::

    python benchmarks/first_run.py --out benchmarks/results/first_run.json
    python benchmarks/first_run.py --profile   # adds a third, profiled cold run: what numba compiles

The first run compiles the kernels, the second (same clone) loads them from the cache; a third
(``first_serial``, another fresh clone) is a first run with ``WALKER_PARALLEL_COMPILE=0``, all the
compiling in the walk's own process. CPU time is user + system (``getrusage``), of the walk's process
and of the second process that compiles part of the kernels meanwhile on a first run
(:func:`walker.fused.compile_in_background`) apart: on 2 free cores the first run's wall time is about
the walk process's CPU time. On a shared machine the wall time is inflated by the other processes,
the CPU time much less, so both are recorded with the 1-min load average. ``--profile`` runs the walk once more with an empty ``NUMBA_CACHE_DIR`` and numba's
``numba:compile`` events recorded: seconds per compiled function, inclusive (with the functions
it calls, which numba compiles first) and exclusive, wall seconds of that run.
Target (issue 9): the first 2-s walk within 20 s of wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_PROFILE = r'''
import json, sys, time
from numba.core import event as ev

class Rec(ev.Listener):
    def __init__(self):
        self.stack, self.rows = [], []
    def on_start(self, event):
        self.stack.append([time.perf_counter(), 0.0])
    def on_end(self, event):
        t0, child = self.stack.pop()
        dt = time.perf_counter() - t0
        if self.stack:
            self.stack[-1][1] += dt
        disp = (event.data or {}).get("dispatcher")
        f = getattr(disp, "py_func", None)
        name = f"{getattr(f, '__module__', '')}.{getattr(f, '__qualname__', disp)}"
        self.rows.append((name, dt, dt - child, len(self.stack)))

rec = Rec()
ev.register("numba:compile", rec)
from walker import cli
try:
    cli.main(sys.argv[2:])
except SystemExit:
    pass
json.dump(rec.rows, open(sys.argv[1], "w"))
'''


_LAUNCH = r'''
import json, resource, runpy, sys
out = sys.argv[1]
sys.argv = ["walker"] + sys.argv[2:]
try:
    runpy.run_module("walker.cli", run_name="__main__")
except SystemExit as e:
    if e.code not in (None, 0):
        raise
own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
json.dump({"cpu_walk_process_s": round(own.ru_utime + own.ru_stime, 2),
           "cpu_second_process_s": round(kids.ru_utime + kids.ru_stime, 2)}, open(out, "w"))
'''


def _walk_run(walk_args, cwd, env, scratch: Path) -> dict:
    """:func:`_run` of ``walker <walk_args>``, with the CPU time of the walk's own process and of its
    children (the second compiling process of a first run) apart."""
    split = scratch / "cpu_split.json"
    res = _run([sys.executable, "-c", _LAUNCH, str(split)] + walk_args, cwd, env)
    res.update(json.loads(split.read_text()))
    return res


def _fresh_clone(dst: Path) -> Path:
    subprocess.run(["git", "clone", "-q", str(ROOT), str(dst)], check=True)
    stale = [p for p in dst.rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert not stale, f"a fresh clone has no numba cache: {stale[:3]}"
    return dst


def _run(cmd, cwd, env) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    return {"wall_s": round(wall, 2), "cpu_user_s": round(after.ru_utime - before.ru_utime, 2),
            "cpu_system_s": round(after.ru_stime - before.ru_stime, 2),
            "load_average_1min_start_end": [round(load, 2), round(os.getloadavg()[0], 2)]}


def _profile_summary(rows, top: int) -> dict:
    agg = {}
    for name, incl, excl, depth in rows:
        a = agg.setdefault(name, {"compiles": 0, "exclusive_s": 0.0, "inclusive_s": 0.0})
        a["compiles"] += 1
        a["exclusive_s"] += excl
        if depth == 0:
            a["inclusive_s"] += incl
    ranked = sorted(agg.items(), key=lambda kv: -kv[1]["exclusive_s"])
    return {"compiles": len(rows), "functions": len(agg),
            "top_level_s": round(sum(r[1] for r in rows if r[3] == 0), 2),
            "top_exclusive": [{"function": k, **{kk: (round(vv, 2) if isinstance(vv, float) else vv) for kk, vv in v.items()}}
                              for k, v in ranked[:top]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/first_run.json")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--profile", action="store_true", help="a third, profiled cold run (numba compile events)")
    ap.add_argument("--top", type=int, default=25, help="functions listed by --profile")
    ap.add_argument("--no-serial", action="store_true", help="skip the first run without the second compiling process")
    ap.add_argument("--note", default=None, help="free text stored in the JSON (e.g. that the machine was shared)")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="walker_first_run_"))
    try:
        clone = _fresh_clone(work / "walker")
        env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "WALKER_NUMBA", "WALKER_PARALLEL"))}
        env["PYTHONPATH"] = str(clone)  # the clone's walker, not an installed one
        walk_args = ["walk", "--duration", str(args.duration), "--out", str(work / "out")]
        walk = [sys.executable, "-m", "walker.cli"] + walk_args
        res = {"command": f"walker walk --duration {args.duration:g}", "target_wall_s": 20.0}
        res["first"] = _walk_run(walk_args, clone, env, work)
        res["second"] = _walk_run(walk_args, clone, env, work)
        if not args.no_serial:
            clone2 = _fresh_clone(work / "walker_serial")
            res["first_serial"] = _walk_run(walk_args, clone2, dict(env, PYTHONPATH=str(clone2), WALKER_PARALLEL_COMPILE="0"),
                                            work)
        if args.profile:
            penv = dict(env, NUMBA_CACHE_DIR=str(work / "numba_cache"))
            rows_file = work / "compile_events.json"
            prof = _run([sys.executable, "-c", _PROFILE, str(rows_file)] + walk[3:], clone, penv)
            rows = json.loads(rows_file.read_text())
            res["profile"] = {"run": prof, **_profile_summary(rows, args.top)}
        from walker.body.plant import drake_version

        import numba

        res.update({"drake_version": drake_version(), "numba_version": numba.__version__,
                    "machine": {"python": platform.python_version(), "processor": platform.machine(),
                                "cpu_count": os.cpu_count(), "niceness": os.nice(0)},
                    "note": args.note})
    finally:
        shutil.rmtree(work, ignore_errors=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({k: res[k] for k in ("first", "second", "first_serial") if k in res}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
