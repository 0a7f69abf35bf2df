"""The ``walker tune`` command line (see :mod:`walker.tuning.run` for what a run does and writes)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from ..model.scenario import ScenarioError, load_scenario
from ..studies.reporting import jsonable as _jsonable
from .backends import DEFAULT_TIMEOUT_S
from .objectives import OBJECTIVES
from .run import DEFAULT_GENERATIONS, DEFAULT_SEED, DEFAULT_SIGMA, _objective_instance, tune
from .space import TuningError, tunable


def add_parser(subparsers) -> None:
    """Add ``walker tune`` to the ``walker`` command's subparsers."""
    p = subparsers.add_parser(
        "tune", help="CMA-ES tuning of the controller (paper eq. 22-23), parallel and resumable",
        description="CMA-ES tuning with the paper's cost (or another objective). Every generation is checkpointed in "
                    "--out; --resume continues a killed run without repeating finished evaluations.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--objective", default=None, metavar="NAME",
                   help=f"what to minimise: {', '.join(OBJECTIVES)} (default: walking), or another "
                        "walker.tuning.objectives.Objective subclass by import path package.module:Class")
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
