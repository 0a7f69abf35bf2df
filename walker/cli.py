"""The ``walker`` command.

::

    walker reach {center-out,sinusoid,random} [--out DIR] [--scenario FILE] [--set key=value ...]
    walker diagram [--out DIR]
    walker replay-shot RUN_DIR [--at start end 7.5 ...] [--out DIR] [--size 1280x720]
    walker tune [--objective NAME] [--params NAME ...] [--workers W | --scheduler ADDRESS] [--out DIR] [--resume] ...
    walker push [--direction D ...] [--onsets N] [--params NAME] [--workers W] [--out DIR] [--set key=value ...]
    walker robustness [--params NAME] [--workers W] [--quick] [--resume] [--out DIR] [--set key=value ...]
    walker obstacle [--strategy over|around ...] [--params NAME] [--workers W] [--out DIR] [--set key=value ...]
    walker speed [--lean DEG ...] [--duration S] [--params NAME] [--workers W] [--out DIR] [--set key=value ...]
    walker turn [--target DEG ...] [--duration S] [--params NAME] [--workers W] [--out DIR] [--set key=value ...]

Each command imports its study when it runs (the lazy imports below): a command loads and
compiles only what it needs (the studies, their diagrams and compiled kernels are heavy).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .model.scenario import ScenarioError, load_scenario
from .tuning.cli import add_parser as add_tune_parser


def _out_dir(command: str, path: str) -> Path | None:
    """The output folder, created; None (after saying why) if it cannot be."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"walker {command}: --out {out}: cannot create or use it ({e.strerror or e})", file=sys.stderr)
        return None
    return out


def _reach(args) -> int:
    from .studies.reaching import ReachScenario, run_study  # lazy: see the module docstring

    overrides = [f"study={args.study}"] + list(args.set or [])
    try:
        scn = load_scenario(ReachScenario, args.scenario, overrides)
    except (ScenarioError, ValueError) as e:
        print(f"walker reach: invalid scenario: {e}", file=sys.stderr)
        return 2
    out = _out_dir("reach", args.out or f"runs/reach-{args.study}")
    if out is None:
        return 2
    summary = run_study(scn, out, replay=not args.no_replay)
    print(json.dumps({k: summary[k] for k in ("study", "status", "reason", "metrics", "paper") if k in summary}, indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0 if summary.get("status") == "completed" else 1


def _walk(args) -> int:
    from .studies.reporting import jsonable  # lazy: see the module docstring
    from .studies.walking import WalkScenario, load_params_file, run_walk  # lazy: see the module docstring

    overrides = []
    try:
        overrides += [(k, float(v)) for k, v in load_params_file(args.params).items()]
        if args.duration is not None:
            overrides.append(("duration_s", float(args.duration)))
        overrides += list(args.set or [])
        scn = load_scenario(WalkScenario, args.scenario, overrides)
    except (ScenarioError, ValueError, OSError) as e:
        print(f"walker walk: invalid scenario: {e}", file=sys.stderr)
        return 2
    out = _out_dir("walk", args.out or "runs/walk")
    if out is None:
        return 2
    s = run_walk(scn, out, replay=not args.no_replay)
    keys = ("fell", "fall_time_s", "fall_reason", "stop_reason", "duration_s", "distance_m", "speed_m_s", "cadence_steps_per_min",
            "step_length_m", "step_width_m", "stance_fraction", "double_support_fraction", "n_steps", "joint_rmse_normalized", "human_reference",
            "paper", "human_range")
    print(json.dumps(jsonable({k: s[k] for k in keys}), indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0


def _replay_shot(args) -> int:
    from .studies.animation import screenshot  # lazy: see the module docstring

    run = Path(args.run)
    html = run / "replay.html" if run.is_dir() else run
    if not html.is_file():
        print(f"walker replay-shot: {html} does not exist (a run folder of walker walk/reach with its replay.html, "
              f"or the HTML file itself)", file=sys.stderr)
        return 2
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
        if not (64 <= w <= 4096 and 64 <= h <= 4096):
            raise ValueError
    except ValueError:
        print(f"walker replay-shot: --size {args.size!r} must be WIDTHxHEIGHT, each 64..4096 pixels", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else html.parent
    for at in args.at:
        if at in ("start", "end"):
            t, name = (0.0, "start") if at == "start" else (1e9, "end")  # the viewer clamps a seek to the recording
        else:
            try:
                t = float(at)
            except ValueError:
                print(f"walker replay-shot: --at {at!r} must be 'start', 'end' or a time in seconds", file=sys.stderr)
                return 2
            if t < 0:
                print(f"walker replay-shot: --at {at!r} must be >= 0 s", file=sys.stderr)
                return 2
            name = f"t{t:g}s"
        try:
            print(screenshot(html, out / f"replay_{name}.png", t, size=(w, h)))
        except (FileNotFoundError, RuntimeError) as e:
            print(f"walker replay-shot: {e}", file=sys.stderr)
            return 1
    return 0


def _push(args) -> int:
    from .studies.push import run_cli  # lazy: see the module docstring

    return run_cli(args)


def _robustness(args) -> int:
    from .studies.robustness import run_cli  # lazy: see the module docstring

    return run_cli(args)


def _obstacle(args) -> int:
    from .studies.obstacle import run_cli  # lazy: see the module docstring

    return run_cli(args)


def _speed(args) -> int:
    from .studies.speed import run_cli  # lazy: see the module docstring

    return run_cli(args)


def _turn(args) -> int:
    from .studies.turn import run_cli  # lazy: see the module docstring

    return run_cli(args)


def _diagram(args) -> int:
    from .diagrams import write_diagrams  # lazy: see the module docstring

    for p in write_diagrams(Path(args.out)):
        print(p)
    return 0


def _study_options(p, name: str, set_example: str) -> None:
    """The options every study command shares, read by :func:`walker.studies.push.cli_scenario`:
    ``--params``, ``--workers``, ``--scenario``, ``--set`` (``set_example`` in its help) and ``--out``
    (default ``runs/<name>``)."""
    p.add_argument("--params", default="drake", help="controller parameter set or YAML file, as for walker walk")
    p.add_argument("--workers", type=int, default=2, help="worker processes (1 = in this process)")
    p.add_argument("--scenario", help="YAML scenario file (see scenario.yaml in any output folder)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=f"override a scenario field, e.g. {set_example}")
    p.add_argument("--out", help=f"output folder (default runs/{name})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="walker", description="Neuromuscular model of human walking (Ramadan et al. 2022) on Drake")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reach", help="voluntary swing-leg movements with a fixed trunk (paper Figs. 3-5)")
    r.add_argument("study", choices=("center-out", "sinusoid", "random"))
    r.add_argument("--out", help="output folder (default runs/reach-STUDY)")
    r.add_argument("--scenario", help="YAML scenario file (see scenario.yaml in any output folder)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field, e.g. --set random.movements_per_time=10")
    r.add_argument("--no-replay", action="store_true", help="skip the Meshcat HTML replay")
    r.set_defaults(func=_reach)
    w = sub.add_parser("walk", help="steady 3-D walking from the mid-stride initial state (paper Fig. 2)")
    w.add_argument("--duration", type=float, help="simulated seconds (default 20)")
    w.add_argument("--out", help="output folder (default runs/walk)")
    w.add_argument("--params", default="drake",
                   help="controller parameters: 'drake' (default: the Drake re-tune of walker/model/data/params_drake.yaml, "
                        "with a double-support window), 'drake-no-ds' (as-built double support), 'authors' (the "
                        "published 53 values), 'drake-cmaes', 'drake-theta0' (first re-tunes), or a YAML file "
                        "(a best.yaml of walker tune, or a name: value mapping)")
    w.add_argument("--scenario", help="YAML scenario file")
    w.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario field, e.g. --set contact_solver=sap")
    w.add_argument("--no-replay", action="store_true", help="skip the Meshcat HTML replay")
    w.set_defaults(func=_walk)
    d = sub.add_parser("diagram", help="regenerate diagrams/ (Graphviz .dot and .svg of each diagram)")
    d.add_argument("--out", default="diagrams")
    d.set_defaults(func=_diagram)
    s = sub.add_parser("replay-shot", help="screenshots of a run's replay.html in headless Chromium (start, end or any time)")
    s.add_argument("run", metavar="RUN_DIR", help="output folder of walker walk / walker reach (or a replay HTML file)")
    s.add_argument("--at", nargs="+", default=["start", "end"], metavar="T",
                   help="'start', 'end' or seconds into the replay (default: start end); writes replay_<T>.png")
    s.add_argument("--out", help="folder of the PNGs (default: the run folder)")
    s.add_argument("--size", default="1280x720", help="window size WIDTHxHEIGHT in pixels (default 1280x720)")
    s.set_defaults(func=_replay_shot)
    add_tune_parser(sub)  # CMA-ES tuning: walker/tuning/
    p = sub.add_parser(
        "push", help="push recovery: largest 0.2-s trunk push survived per direction (paper 'Robustness')",
        description="The paper's push protocol (50 N steps until a fall, then 5 N steps) at several heel strikes of steady "
                    "walking; writes summary.json (min and median over onsets beside the paper's), trials.csv and a "
                    "figure per direction. Definitions: walker/studies/push.py.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--direction", action="append", metavar="{forward,backward,medial,lateral}",
                   help="push direction (repeat; default all four)")
    p.add_argument("--onsets", type=int, help="heel strikes at which the protocol is repeated (default 4, legs alternate)")
    _study_options(p, "push", "--set survive_s=6 --set walk.contact_solver=sap")
    p.set_defaults(func=_push)
    r = sub.add_parser(
        "robustness", help="the gait's basin: long walk, perturbed starts, solvers, period, substeps, parameters, pushes",
        description="Runs every robustness check (walker/studies/robustness.py) and writes summary.json with "
                    "checks and all_passed; each finished check is appended to checks.jsonl, --resume skips them.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    r.add_argument("--quick", action="store_true", help="smoke run: 2-s walks, 2 perturbations, a 2-force push at 1 onset")
    r.add_argument("--resume", action="store_true", help="continue the run in --out, skipping finished checks")
    _study_options(r, "robustness", "--set walk.contact_solver=sap --set push.onsets=2")
    r.set_defaults(func=_robustness)
    o = sub.add_parser(
        "obstacle", help="obstacle avoidance: step over boxes of rising height and around boxes of rising width (paper Fig. 6)",
        description="Eq. (24) targets for one scheduled step (walker/supraspinal/obstacle.py) and a box in the scene "
                    "(walker/body/obstacles.py); heights 15/20/25 cm then higher until a failure, widths 5/10 cm medially "
                    "and laterally then wider. Writes summary.json, trials.csv, obstacle_fig6.png. Definitions: "
                    "walker/studies/obstacle.py.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    o.add_argument("--strategy", action="append", metavar="{over,around}", help="repeat; default both")
    _study_options(o, "obstacle", "--set margin_m=0.03 --set step=16")
    o.set_defaults(func=_obstacle)
    sp = sub.add_parser(
        "speed", help="speed control by the trunk lean: steady speed and cadence vs theta_ref, linear fit (paper Fig. 7)",
        description="Walks the model at trunk-lean references drawn uniformly from 6-8.5 deg (seeded) or given with --lean, "
                    "and writes summary.json (speed, cadence, fit and R^2 beside the paper's and the original model's table), "
                    "runs.csv and speed.png. Definitions: walker/studies/speed.py.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    sp.add_argument("--lean", action="append", type=float, metavar="DEG",
                    help="trunk-lean reference [deg] (repeat; default: 13 drawn from [6, 8.5] with the scenario's seed)")
    sp.add_argument("--duration", type=float, help="simulated seconds per run (default 40)")
    _study_options(sp, "speed", "--set seed=3 --set settle_s=8 --set walk.contact_solver=sap")
    sp.set_defaults(func=_speed)
    tu = sub.add_parser(
        "turn", help="direction control by a hip-roll offset outside a heading band: paths and headings (paper Fig. 8)",
        description="Walks the model toward desired trunk headings (default 0, 15, 30, 45 deg; 100 s each) with the "
                    "heading controller of walker/supraspinal/heading.py, and writes summary.json (time and distance "
                    "to reach each heading, hold error, beside the paper's), headings.csv and turn.png. "
                    "Definitions: walker/studies/turn.py.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    tu.add_argument("--target", action="append", type=float, metavar="DEG",
                    help="desired heading [deg], positive = left (repeat; default 0 15 30 45)")
    tu.add_argument("--duration", type=float, help="simulated seconds per run (default 100)")
    _study_options(tu, "turn", "--set walk.heading_offset_rad=0.05 --set walk.heading_band_deg=3")
    tu.set_defaults(func=_turn)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
