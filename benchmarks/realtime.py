"""Real-time factor (simulated s per wall s, one core) of the bare plant and the diagrams.

Measured side by side in one run, so their ratio is meaningful on any machine::

    python benchmarks/realtime.py --out benchmarks/results/realtime.json

* ``bare_plant_rtf`` — the fixed-trunk plant alone at the same step, its joints held
  by a C++ PD law (joint torques from a ``MatrixGain`` on the state): the floor that
  no controller can beat;
* ``fixed_trunk_rtf`` — the full fixed-trunk diagram (planner, internal model, stretch
  reflex, 22 muscles) during the centre-out study;
* ``walking_rtf`` — what ``walker walk`` runs by default (default contact solver, TAMSI; the
  default parameter set; the default ``controller = fused``, :mod:`walker.fused`) over its
  first 4 s from the mid-stride initial state, ``walking_block_diagram_rtf`` the same walk with
  ``controller = block_diagram`` (one Drake block per subsystem, the reference form; the same
  trajectory), and ``bare_walking_plant_rtf`` the floating plant alone on the ground at the
  same step (zero joint torques).

Each figure is the best of ``--repeats`` runs (``median`` gives the medians; the VM this
project is developed on varies by ±20 % from run to run).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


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


def walking(sim_time: float, contact_solver: str = "tamsi", controller: str | None = None) -> float:
    """The default scenario of ``walker walk`` (its default ``controller``, or the one named)."""
    from walker.studies import walking as W
    from walker.model.scenario import load_scenario

    # the default scenario and parameter set of `walker walk`
    overrides = [f"{k}={v}" for k, v in W.load_params_file(W.DEFAULT_PARAM_SET).items()] + [f"contact_solver={contact_solver}"]
    if controller is not None:
        overrides.append(f"controller={controller}")
    _, sim = W.make_simulator(load_scenario(W.WalkScenario, None, overrides))
    sim.AdvanceTo(0.05)
    t0 = time.perf_counter()
    sim.AdvanceTo(0.05 + sim_time)
    return sim_time / (time.perf_counter() - t0)


def bare_walking_plant(sim_time: float, contact_solver: str = "tamsi", period: float = 1e-3) -> float:
    """The floating plant on the ground with zero joint torques, from the walking initial state (≤ 2 s: it falls)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from walker.body.plant import add_body

    b = DiagramBuilder()
    body = add_body(b, time_step=period, contact_approximation=contact_solver)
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
    args = ap.parse_args(argv)
    _pin_one_core()
    res = {"bare_plant_rtf": [], "fixed_trunk_rtf": [], "walking_rtf": [], "walking_block_diagram_rtf": [],
           "bare_walking_plant_rtf": []}
    fixed_trunk(0.05)  # warm-up (numba, imports)
    walking(0.05)
    walking(0.05, controller="block_diagram")
    for _ in range(args.repeats):
        res["bare_plant_rtf"].append(bare_plant(args.sim_time))
        res["fixed_trunk_rtf"].append(fixed_trunk(args.sim_time))
        res["walking_rtf"].append(walking(min(args.sim_time, 4.0)))
        res["walking_block_diagram_rtf"].append(walking(min(args.sim_time, 4.0), controller="block_diagram"))
        res["bare_walking_plant_rtf"].append(bare_walking_plant(1.0))
    out = {k: max(v) for k, v in res.items()}
    out["median"] = {k: float(np.median(v)) for k, v in res.items()}
    out["fixed_trunk_over_bare_plant"] = out["fixed_trunk_rtf"] / out["bare_plant_rtf"]
    out["walking_over_bare_walking_plant"] = out["walking_rtf"] / out["bare_walking_plant_rtf"]
    out["walking_block_diagram_over_bare_walking_plant"] = out["walking_block_diagram_rtf"] / out["bare_walking_plant_rtf"]
    out["contact_solver"] = "tamsi"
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
