"""Real-time factor (simulated s per wall s, one core) of the bare plant and the diagrams.

Measured side by side in one run, so their ratios are meaningful on any machine::

    python benchmarks/realtime.py --out benchmarks/results/realtime.json
    python benchmarks/realtime.py --contact-solvers all --out …   # + every solver this Drake has

* ``bare_plant_rtf`` — the fixed-trunk plant alone at the same step, its joints held
  by a C++ PD law (joint torques from a ``MatrixGain`` on the state): the floor that
  no controller can beat;
* ``fixed_trunk_rtf`` — the full fixed-trunk diagram (planner, internal model, stretch
  reflex, 22 muscles) during the centre-out study;
* ``walking_rtf`` — what ``walker walk`` runs by default (default scenario, contact solver,
  parameter set and ``controller``, i.e. ``fused``, :mod:`walker.fused`) over its first 4 s
  from the mid-stride initial state; ``walking_block_diagram_rtf`` — the same walk with
  ``controller = block_diagram`` (one Drake block per subsystem, the reference form; the same
  trajectory). Should :class:`walker.studies.walking.WalkScenario` have no ``controller``
  field (or default to ``block_diagram``), both are the same runs and ``walking_paths`` says so;
* ``bare_walking_plant_rtf`` — the floating plant alone on the ground at the same step and
  solver (zero joint torques), and ``walking_over_bare_walking_plant`` =
  ``walking_rtf / bare_walking_plant_rtf`` (``walking_block_diagram_over_bare_walking_plant``
  likewise).

``drake_version`` and ``contact_solver`` (the default one, used for the headline figures) are
recorded; ``--contact-solvers`` adds ``by_contact_solver`` with the walking and bare-plant
figures of each solver named (``all``: every solver the installed Drake has).

Each figure is the best of ``--repeats`` runs (``median`` gives the medians; the VM this
project is developed on varies by ±20 % from run to run).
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
sys.path.insert(0, str(ROOT))  # this checkout's walker, not another installed one


def _pin_one_core():
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass


def bare_plant(sim_time: float, period: float = 1e-3) -> float:
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import AffineSystem

    from walker.body.plant import add_body
    from walker.model.params import initial_joint_angles

    b = DiagramBuilder()
    body = add_body(b, time_step=period, fixed_trunk=True, ground=False)
    plant = body.plant
    nq, nv = plant.num_positions(), plant.num_velocities()
    # PD hold about q0: tau = -Kp (q - q0) - Kd qd (Kp 50 N m/rad, Kd 0.5 N m s/rad: stable with the explicit
    # applied force at 1 ms even for the 5e-3 kg m2 foot), a stateless C++ AffineSystem
    q0 = initial_joint_angles()
    K = np.zeros((nv, nq + nv))
    y0 = np.zeros(nv)
    for i, (qi, vi) in enumerate(zip(body.q_joint_index, body.v_joint_index)):
        K[vi, qi] = -50.0
        K[vi, nq + vi] = -0.5
        y0[vi] = 50.0 * q0[i]
    pd = b.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, nq + nv)), np.zeros(0), np.zeros((nv, 0)), K, y0, 0.0))
    b.Connect(plant.get_state_output_port(), pd.get_input_port())
    b.Connect(pd.get_output_port(), plant.get_applied_generalized_force_input_port())
    d = b.Build()
    sim = Simulator(d)
    pc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    body.set_joint_state(pc, q0, np.zeros(8))
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(sim_time)
    return sim_time / (time.perf_counter() - t0)


def fixed_trunk(sim_time: float) -> float:
    from pydrake.systems.analysis import Simulator

    from walker.diagrams import build_fixed_trunk
    from walker.studies.reaching import ReachScenario, center_out_movements, make_schedule

    scn = ReachScenario()
    mv = center_out_movements(scn)
    fd = build_fixed_trunk(make_schedule(mv, scn.leg, scn.hold_other_leg))
    sim = Simulator(fd.diagram)
    fd.initialize(sim.get_mutable_context(), mv.q_start)
    sim.Initialize()
    sim.AdvanceTo(0.05)  # numba compilation and caches out of the timing
    t0 = time.perf_counter()
    sim.AdvanceTo(0.05 + sim_time)
    return sim_time / (time.perf_counter() - t0)


#: the WalkScenario field that picks the controller's implementation (if the package has one)
CONTROLLER_FIELD = "controller"
#: its value for the reference block diagram
BLOCK_DIAGRAM = "block_diagram"


def controller_choice() -> tuple[str | None, tuple]:
    """``(default, choices)`` of ``WalkScenario.controller``, or ``(None, ())`` if there is no such field."""
    import dataclasses

    from walker.studies.walking import WalkScenario

    f = {f.name: f for f in dataclasses.fields(WalkScenario)}.get(CONTROLLER_FIELD)
    if f is None:
        return None, ()
    return f.default, tuple(f.metadata.get("choices", ()))


def walking(sim_time: float, contact_solver: str | None = None, controller: str | None = None) -> float:
    """The default walk of ``walker walk`` (its scenario and parameter set); ``contact_solver`` and
    ``controller`` override the scenario's fields when given."""
    from walker.studies import walking as W
    from walker.model.scenario import load_scenario

    overrides = [f"{k}={v}" for k, v in W.load_params_file(W.DEFAULT_PARAM_SET).items()]
    if contact_solver is not None:
        overrides.append(f"contact_solver={contact_solver}")
    if controller is not None:
        overrides.append(f"{CONTROLLER_FIELD}={controller}")
    _, sim = W.make_simulator(load_scenario(W.WalkScenario, None, overrides))
    sim.AdvanceTo(0.05)
    t0 = time.perf_counter()
    sim.AdvanceTo(0.05 + sim_time)
    return sim_time / (time.perf_counter() - t0)


def bare_walking_plant(sim_time: float, contact_solver: str | None = None, period: float = 1e-3) -> float:
    """The floating plant on the ground with zero joint torques, from the walking initial state (≤ 2 s: it falls)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from walker.body.plant import DEFAULT_CONTACT_SOLVER, add_body

    b = DiagramBuilder()
    body = add_body(b, time_step=period, contact_approximation=contact_solver or DEFAULT_CONTACT_SOLVER)
    zero = b.AddSystem(ConstantVectorSource(np.zeros(body.plant.num_velocities())))
    b.Connect(zero.get_output_port(), body.plant.get_applied_generalized_force_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(sim_time)
    return sim_time / (time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/realtime.json")
    ap.add_argument("--sim-time", type=float, default=4.0, help="simulated seconds per measurement")
    ap.add_argument("--repeats", type=int, default=3, help="best of N")
    ap.add_argument("--contact-solvers", nargs="*", default=[], metavar="SOLVER",
                    help="also measure walking and the bare walking plant with these solvers ('all': every one "
                         "the installed Drake has)")
    args = ap.parse_args(argv)
    _pin_one_core()
    from walker.body.plant import available_contact_solvers, check_contact_solver, drake_version
    from walker.studies.walking import WalkScenario

    default_solver = WalkScenario().contact_solver
    extra = list(available_contact_solvers()) if args.contact_solvers == ["all"] else args.contact_solvers
    extra = [check_contact_solver(c, "--contact-solvers") for c in extra if c != default_solver]
    ctrl_default, ctrl_choices = controller_choice()
    if ctrl_default is None:
        paths = (f"WalkScenario has no '{CONTROLLER_FIELD}' field: the walk of `walker walk` is the block diagram, "
                 "so walking_rtf and walking_block_diagram_rtf are the same runs")
        block = None
    elif BLOCK_DIAGRAM not in ctrl_choices:
        raise SystemExit(f"WalkScenario.{CONTROLLER_FIELD} has no {BLOCK_DIAGRAM!r} choice ({', '.join(ctrl_choices)})")
    elif ctrl_default == BLOCK_DIAGRAM:
        paths = (f"{CONTROLLER_FIELD} defaults to {BLOCK_DIAGRAM}: walking_rtf and walking_block_diagram_rtf "
                 "are the same runs")
        block = None
    else:
        paths = (f"walking_rtf: {CONTROLLER_FIELD}={ctrl_default} (the default); "
                 f"walking_block_diagram_rtf: {CONTROLLER_FIELD}={BLOCK_DIAGRAM}; measured alternately")
        block = BLOCK_DIAGRAM

    keys = ["bare_plant_rtf", "fixed_trunk_rtf", "walking_rtf", "walking_block_diagram_rtf", "bare_walking_plant_rtf"]
    res = {k: [] for k in keys}
    by_solver = {c: {"walking_rtf": [], "bare_walking_plant_rtf": []} for c in extra}
    fixed_trunk(0.05)  # warm-up (numba, imports)
    walking(0.05)
    if block is not None:
        walking(0.05, controller=block)
    for _ in range(args.repeats):
        res["bare_plant_rtf"].append(bare_plant(args.sim_time))
        res["fixed_trunk_rtf"].append(fixed_trunk(args.sim_time))
        w = min(args.sim_time, 4.0)
        res["walking_rtf"].append(walking(w))
        res["walking_block_diagram_rtf"].append(walking(w, controller=block) if block else res["walking_rtf"][-1])
        res["bare_walking_plant_rtf"].append(bare_walking_plant(1.0))
        for c in extra:
            by_solver[c]["walking_rtf"].append(walking(w, contact_solver=c))
            if block:
                by_solver[c].setdefault("walking_block_diagram_rtf", []).append(walking(w, contact_solver=c, controller=block))
            by_solver[c]["bare_walking_plant_rtf"].append(bare_walking_plant(1.0, contact_solver=c))
    out = {k: max(v) for k, v in res.items()}
    out["median"] = {k: float(np.median(v)) for k, v in res.items()}
    out["fixed_trunk_over_bare_plant"] = out["fixed_trunk_rtf"] / out["bare_plant_rtf"]
    out["walking_over_bare_walking_plant"] = out["walking_rtf"] / out["bare_walking_plant_rtf"]
    out["walking_block_diagram_over_bare_walking_plant"] = out["walking_block_diagram_rtf"] / out["bare_walking_plant_rtf"]
    out["walking_paths"] = paths
    out["drake_version"] = drake_version()
    out["contact_solver"] = default_solver
    out["contact_solvers_available"] = list(available_contact_solvers())
    if extra:
        out["by_contact_solver"] = {default_solver: {k: out[k] for k in (
            "walking_rtf", "walking_block_diagram_rtf", "bare_walking_plant_rtf", "walking_over_bare_walking_plant")}}
        for c, r in by_solver.items():
            best = {k: max(v) for k, v in r.items()}
            best.setdefault("walking_block_diagram_rtf", best["walking_rtf"])
            best["walking_over_bare_walking_plant"] = best["walking_rtf"] / best["bare_walking_plant_rtf"]
            out["by_contact_solver"][c] = {**best, "samples": r}
    out["samples"] = res
    out["sim_time_s"] = args.sim_time
    out["period_s"] = 1e-3
    out["machine"] = {"python": platform.python_version(), "processor": platform.processor() or platform.machine(), "cores_used": 1}
    p = Path(args.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2))
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}, indent=2))


if __name__ == "__main__":
    main()
