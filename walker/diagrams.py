"""Builder functions: the model's Simulink architecture as Drake diagrams.

``build_fixed_trunk`` — the swing-leg study body (paper "Swing leg movement"): trunk
welded in space, both legs hanging free; the swing-leg controller (planner →
internal model → stretch reflex → muscles) drives the legs whose joints are planned.

Signal flow (MODEL_SPEC §1.2, fixed-trunk subset)::

    plant.state ─► joint_state (q, q̇) ─┬─► MusculoskeletalGeometry ─► l_mtu, v_mtu, R
                                        ├─► JointLimits ─► τ_limit
                                        ├─► LPF 0.01 s ─► q̂, q̂̇ ─► InverseDynamics
                                        └─► MinimumJerkPlanner ◄─ q̈, schedule (target, phase, mask)
    planner ─► desired_acceleration ─► InverseDynamics ─► τ̃ ─► ForceDistribution ─► F̃
    F̃, f_l, f_v, l_ce ─► InverseMuscleModel ─► u ─► StretchReflex ─► S ─► MuscleBank
    MuscleBank.force ─► MuscleTorques ─► τ_muscle (+ τ_limit) ─► plant.applied_generalized_force
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, MatrixGain

from . import body as body_mod
from .filters import low_pass_filter
from .muscles import MuscleBank, MuscleTorques, MusculoskeletalGeometry, mtu_lengths
from .params import N_JOINTS, raw
from .spinal import StretchReflex
from .supraspinal import ForceDistribution, InverseDynamics, InverseMuscleModel, MinimumJerkPlanner

#: LPF time constant of the internal model's state estimate [s] (§1.3 q_delayed, §8 item 1)
STATE_ESTIMATE_TAU = float(raw()["control"]["first_order_filters"]["q_delayed"]["tau"])


@dataclass
class FixedTrunkDiagram:
    """The built diagram and handles a user needs to set, run and read it."""

    diagram: object
    body: object
    plant: object
    muscles: MuscleBank
    reflex: StretchReflex
    planner: MinimumJerkPlanner
    inverse_muscle: InverseMuscleModel
    state_estimate: object
    loggers: dict
    period: float
    trunk_height: float

    def initialize(self, context, q0, qd0=None):
        """Set the state at t = 0 (MODEL_SPEC §2.9 conventions).

        Joints at ``q0`` (8), velocities ``qd0`` (default 0); muscles with A = 0.01 and a
        just-slack tendon (l_ce = l_mtu − l_slack, so F = 0 and v_ce = −v_max); state
        estimate LPFs at their inputs; stretch-reflex LPFs at their inputs (û = u(0),
        l̂ = l_ce(0), v̂ = −v_max) and the u̇ filter at zero state (its start-up spike is
        part of the reference behaviour).
        """
        q0 = np.asarray(q0, float)
        qd0 = np.zeros(N_JOINTS) if qd0 is None else np.asarray(qd0, float)
        d = self.diagram
        pc = self.plant.GetMyMutableContextFromRoot(context)
        self.body.set_joint_state(pc, q0, qd0)
        mc = self.muscles.GetMyMutableContextFromRoot(context)
        self.muscles.set_initial_state(mc, mtu_lengths(q0))
        sc = self.state_estimate.GetMyMutableContextFromRoot(context)
        sc.SetDiscreteState(np.concatenate([q0, qd0]))
        l_ce0 = self.muscles.GetOutputPort("fiber_length").Eval(mc)
        v_ce0 = self.muscles.GetOutputPort("fiber_velocity").Eval(mc)
        u0 = self.inverse_muscle.GetOutputPort("descending_command").Eval(self.inverse_muscle.GetMyContextFromRoot(context))
        self.reflex.set_initial_state(self.reflex.GetMyMutableContextFromRoot(context), u0, l_ce0, v_ce0)
        return d


def build_fixed_trunk(schedule, *, period: float = 1e-3, trunk_height: float = 1.5, muscle_substeps: int | None = None,
                      force_distribution: str = "as_built", log_period: float | None = None,
                      state_estimate_tau: float = STATE_ESTIMATE_TAU) -> FixedTrunkDiagram:
    """Fixed-trunk diagram driven by ``schedule``, a system with outputs ``target`` (24),
    ``phase`` (2) and ``swing_mask`` (8) (see :class:`walker.experiments.reaching.MovementSchedule`).

    ``period`` is the plant step and the period of every discrete block [s];
    ``state_estimate_tau`` the time constant of the internal model's state estimate
    (as built 0.01 s; 0 = undelayed by one period only).
    """
    builder = DiagramBuilder()
    body = body_mod.add_body(builder, time_step=period, fixed_trunk=True, trunk_position_model=(0.0, trunk_height, 0.0), ground=False)
    plant = body.plant

    joints = builder.AddNamedSystem("joint_state", body.joint_state_selector())
    builder.Connect(plant.get_state_output_port(), joints.get_input_port())
    nv = plant.num_velocities()
    sel_acc = np.zeros((N_JOINTS, nv))
    sel_acc[np.arange(N_JOINTS), body.v_joint_index] = 1.0
    qdd = builder.AddNamedSystem("joint_acceleration", MatrixGain(sel_acc))
    builder.Connect(plant.get_generalized_acceleration_output_port(), qdd.get_input_port())

    geometry = builder.AddNamedSystem("musculoskeletal_geometry", MusculoskeletalGeometry())
    builder.Connect(joints.get_output_port(), geometry.GetInputPort("joint_state"))
    kwargs = {} if muscle_substeps is None else {"substeps": muscle_substeps}
    muscles = builder.AddNamedSystem("muscles", MuscleBank(period=period, **kwargs))
    builder.Connect(geometry.GetOutputPort("mtu_length"), muscles.GetInputPort("mtu_length"))
    builder.Connect(geometry.GetOutputPort("mtu_velocity"), muscles.GetInputPort("mtu_velocity"))
    torques = builder.AddNamedSystem("muscle_torques", MuscleTorques())
    builder.Connect(geometry.GetOutputPort("moment_arms"), torques.GetInputPort("moment_arms"))
    builder.Connect(muscles.GetOutputPort("force"), torques.GetInputPort("force"))
    limits = builder.AddNamedSystem("joint_limits", body_mod.JointLimits())
    builder.Connect(joints.get_output_port(), limits.GetInputPort("joint_state"))
    total = builder.AddNamedSystem("joint_torque", Adder(2, N_JOINTS))
    builder.Connect(torques.GetOutputPort("joint_torque"), total.get_input_port(0))
    builder.Connect(limits.GetOutputPort("joint_torque"), total.get_input_port(1))
    to_plant = builder.AddNamedSystem("torque_to_generalized_force", body.joint_torque_to_generalized_force())
    builder.Connect(total.get_output_port(), to_plant.get_input_port())
    builder.Connect(to_plant.get_output_port(), plant.get_applied_generalized_force_input_port())

    # supraspinal: schedule -> planner -> internal model
    sched = builder.AddNamedSystem("schedule", schedule)
    planner = builder.AddNamedSystem("planner", MinimumJerkPlanner(period=period))
    builder.Connect(joints.get_output_port(), planner.GetInputPort("joint_state"))
    builder.Connect(qdd.get_output_port(), planner.GetInputPort("joint_acceleration"))
    for name in ("target", "phase", "swing_mask"):
        builder.Connect(sched.GetOutputPort(name), planner.GetInputPort(name))

    estimate = builder.AddNamedSystem("state_estimate", low_pass_filter(state_estimate_tau, 2 * N_JOINTS, period))
    builder.Connect(joints.get_output_port(), estimate.get_input_port())
    base = builder.AddNamedSystem(
        "trunk_state", ConstantVectorSource(np.array([0.0, trunk_height, 0.0] + [0.0] * 9))
    )
    ctrl_plant, ctrl = body_mod.make_controller_plant()
    inv_dyn = builder.AddNamedSystem(
        "inverse_dynamics", InverseDynamics(ctrl_plant, ctrl.q_joint_index, ctrl.v_joint_index, ctrl.trunk, body_mod.R_WM)
    )
    builder.Connect(estimate.get_output_port(), inv_dyn.GetInputPort("joint_state"))
    builder.Connect(base.get_output_port(), inv_dyn.GetInputPort("base_state"))
    builder.Connect(planner.GetOutputPort("desired_acceleration"), inv_dyn.GetInputPort("desired_acceleration"))
    dist = builder.AddNamedSystem("force_distribution", ForceDistribution(force_distribution))
    builder.Connect(inv_dyn.GetOutputPort("joint_torque"), dist.GetInputPort("joint_torque"))
    builder.Connect(geometry.GetOutputPort("moment_arms"), dist.GetInputPort("moment_arms"))
    inv_mus = builder.AddNamedSystem("inverse_muscle_model", InverseMuscleModel())
    builder.Connect(dist.GetOutputPort("muscle_force"), inv_mus.GetInputPort("muscle_force"))
    for name in ("force_length", "force_velocity", "fiber_length"):
        builder.Connect(muscles.GetOutputPort(name), inv_mus.GetInputPort(name))

    # spinal: stretch reflex of the swing leg
    reflex = builder.AddNamedSystem("stretch_reflex", StretchReflex(period=period))
    builder.Connect(inv_mus.GetOutputPort("descending_command"), reflex.GetInputPort("descending_command"))
    builder.Connect(muscles.GetOutputPort("fiber_length"), reflex.GetInputPort("fiber_length"))
    builder.Connect(muscles.GetOutputPort("fiber_velocity"), reflex.GetInputPort("fiber_velocity"))
    builder.Connect(reflex.GetOutputPort("stimulation"), muscles.GetInputPort("stimulation"))

    lp = period if log_period is None else log_period
    loggers = {
        "joint_state": LogVectorOutput(joints.get_output_port(), builder, lp),
        "desired_acceleration": LogVectorOutput(planner.GetOutputPort("desired_acceleration"), builder, lp),
        "target": LogVectorOutput(sched.GetOutputPort("target"), builder, lp),
        "desired_torque": LogVectorOutput(inv_dyn.GetOutputPort("joint_torque"), builder, lp),
        "muscle_torque": LogVectorOutput(torques.GetOutputPort("joint_torque"), builder, lp),
        "descending_command": LogVectorOutput(inv_mus.GetOutputPort("descending_command"), builder, lp),
        "stimulation": LogVectorOutput(reflex.GetOutputPort("stimulation"), builder, lp),
        "muscle_force": LogVectorOutput(muscles.GetOutputPort("force"), builder, lp),
        "activation": LogVectorOutput(muscles.GetOutputPort("activation"), builder, lp),
    }
    for name, lg in loggers.items():
        lg.set_name(f"log_{name}")
    diagram = builder.Build()
    diagram.set_name("fixed_trunk_walker")
    return FixedTrunkDiagram(diagram, body, plant, muscles, reflex, planner, inv_mus, estimate, loggers, period, trunk_height)


def write_diagrams(out_dir) -> list:
    """Write Graphviz renderings of every diagram into ``out_dir``: ``NAME.dot`` and ``NAME.svg``.

    The ``.svg`` needs Graphviz's ``dot`` (Debian package ``graphviz``).
    """
    import shutil
    import subprocess
    from pathlib import Path

    from .experiments.reaching import MovementSchedule
    from .params import initial_joint_angles

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    q0 = initial_joint_angles()
    sched = MovementSchedule([0.0], [0.5], [q0], np.ones(N_JOINTS))
    fd = build_fixed_trunk(sched)
    written = []
    for name, depth in (("fixed_trunk", 1),):
        dot = fd.diagram.GetGraphvizString(max_depth=depth, options={"plant/split": "I/O"})
        p = out / f"{name}.dot"
        p.write_text(dot)
        written.append(p)
        exe = shutil.which("dot")
        if exe is None:
            raise RuntimeError("Graphviz 'dot' not found: install it (apt-get install graphviz) to render .svg files")
        svg = out / f"{name}.svg"
        subprocess.run([exe, "-Tsvg", str(p), "-o", str(svg)], check=True)
        written.append(svg)
    return written
