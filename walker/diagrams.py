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

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Demultiplexer, LogVectorOutput, MatrixGain

from .body import plant as body_mod
from .body.perturbation import PushPulse
from .model.params import N_JOINTS, N_MUSCLES, initial_joint_angles, mat_file, raw
from .muscles.mtu import SIGNALS, MuscleBank, MuscleTorques, MusculoskeletalGeometry, mtu_lengths
from .sensors.contact import ContactSensor
from .sensors.filters import low_pass_filter
from .sensors.vestibular import add_vestibular
from .spinal.leg_selector import LegSelector
from .spinal.stance_reflexes import add_stance_reflexes
from .spinal.stretch_reflex import StretchReflex
from .supraspinal.balance import BalanceControl
from .supraspinal.internal_model import ForceDistribution, InverseDynamics, InverseMuscleModel, distribute_forces
from .supraspinal.planner import MinimumJerkPlanner
from .supraspinal.schedule import MovementSchedule
from .supraspinal.state_machine import STEP_DURATION, GaitStateMachine

#: LPF time constant of the internal model's state estimate [s] (§1.3 q_delayed, §8 item 1)
STATE_ESTIMATE_TAU = float(raw()["control"]["first_order_filters"]["q_delayed"]["tau"])
#: time constant of the torque-lead derivative filter [s] (an option, not in the original)
TORQUE_LEAD_FILTER_TAU = 0.0025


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
    torque_lead: object = None
    inverse_dynamics: object = None
    distribution: object = None

    def initialize(self, context, q0, qd0=None, *, udot_start: str = "zero", muscle_start: str = "slack"):
        """Set the state at t = 0 (MODEL_SPEC §2.9 conventions).

        Joints at ``q0`` (8), velocities ``qd0`` (default 0); muscles with A = 0.01 and a
        just-slack tendon (l_ce = l_mtu − l_slack, so F = 0 and v_ce = −v_max); state
        estimate LPFs at their inputs; stretch-reflex LPFs at their inputs (û = u(0),
        l̂ = l_ce(0), v̂ = −v_max) and the u̇ filter (:func:`reflex_udot_state0`) at zero state
        (``udot_start="zero"``: its start-up spike u(0)/τ is the walking model's as-built
        behaviour, §2.9) or at u(0) (``"u0"``: no spike, as the authors' fixed-trunk runs show).
        ``muscle_start="equilibrium"`` starts the muscles holding the posture at rest instead of
        slack (:func:`walker.muscles.equilibrium.equilibrium_muscle_state`; not in the original).
        """
        q0 = np.asarray(q0, float)
        qd0 = np.zeros(N_JOINTS) if qd0 is None else np.asarray(qd0, float)
        pc = self.plant.GetMyMutableContextFromRoot(context)
        self.body.set_joint_state(pc, q0, qd0)
        mc = self.muscles.GetMyMutableContextFromRoot(context)
        self.muscles.set_initial_state(mc, mtu_lengths(q0))
        if muscle_start == "equilibrium":
            from .muscles.equilibrium import equilibrium_muscle_state
            from .muscles.mtu import moment_arm_matrix

            tau_hold = self.inverse_dynamics.torque(q0, np.zeros(N_JOINTS), np.array([0.0, self.trunk_height, 0.0] + [0.0] * 9),
                                                    np.zeros(N_JOINTS))
            R0 = moment_arm_matrix(q0)
            F_hold = (self.distribution.forces(tau_hold, R0) if isinstance(self.distribution, ForceDistribution)
                      else distribute_forces(tau_hold, R0, 15))  # the weighted one: plain pseudo-inverse
            A0, l_ce0 = equilibrium_muscle_state(F_hold, mtu_lengths(q0))
            mc.SetDiscreteState(np.concatenate([A0, l_ce0]))
        elif muscle_start != "slack":
            raise ValueError(f"muscle_start must be 'slack' or 'equilibrium', got {muscle_start!r}")
        sc = self.state_estimate.GetMyMutableContextFromRoot(context)
        sc.SetDiscreteState(np.concatenate([q0, qd0]))
        l_ce0 = self.muscles.GetOutputPort("fiber_length").Eval(mc)
        v_ce0 = self.muscles.GetOutputPort("fiber_velocity").Eval(mc)
        u0 = self.inverse_muscle.GetOutputPort("descending_command").Eval(self.inverse_muscle.GetMyContextFromRoot(context))
        self.reflex.set_initial_state(self.reflex.GetMyMutableContextFromRoot(context), u0, l_ce0, v_ce0,
                                      reflex_udot_state0(udot_start, u0))
        if self.torque_lead is not None:  # the lead's derivative filter starts settled at τ̃(0)
            tau0 = self.inverse_dynamics.GetOutputPort("joint_torque").Eval(self.inverse_dynamics.GetMyContextFromRoot(context))
            self.torque_lead.GetMyMutableContextFromRoot(context).SetDiscreteState(tau0)


#: start of the stretch reflex's u̇ filter: ``zero`` (as built, start-up spike) or ``u0`` (settled)
UDOT_STARTS = ("zero", "u0")


def reflex_udot_state0(udot_start: str, u0):
    """Initial state of the stretch reflex's u̇ filter ``DER_0.0025(u)`` (output (u − x)/τ):
    0 for ``"zero"`` (as built: the first output is the spike u(0)/τ), u(0) for ``"u0"``."""
    if udot_start not in UDOT_STARTS:
        raise ValueError(f"udot_start must be one of {', '.join(UDOT_STARTS)}; got {udot_start!r}")
    return 0.0 if udot_start == "zero" else np.asarray(u0, float)


@dataclass
class _Core:
    """Blocks shared by every builder (internal)."""

    joints: object
    qdd: object
    geometry: object
    muscles: object
    #: C++ demultiplexed geometry and muscle signals: ``mtu_length``, ``mtu_velocity``,
    #: ``moment_arms`` and :data:`walker.muscles.mtu.SIGNALS` -> output port
    signals: dict
    torques: object
    planner: object
    estimate: object
    inv_dyn: object
    dist: object
    inv_mus: object
    reflex: object
    #: the torque-lead derivative filter (None without a lead); its state starts at τ̃(0)
    torque_lead: object = None


def _add_core(builder, body, period, *, muscle_substeps, force_distribution, state_estimate_tau, state_estimate_x0=None,
              distribution_iterations=None, distribution_exclude=(), limit_aware: bool = False,
              torque_lead=0.0) -> _Core:
    """Musculoskeletal layer and swing-leg controller, wired around ``body.plant``.

    Leaves unconnected: ``muscles.stimulation`` (the spinal output), the planner's
    ``target``, ``phase`` and ``swing_mask``, and ``inverse_dynamics.base_state``.
    """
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
    # one Python output per block, split in C++ (each Python port costs a callback per step)
    split_geo = builder.AddNamedSystem("geometry_signals", Demultiplexer([N_MUSCLES, N_MUSCLES, N_JOINTS * N_MUSCLES]))
    builder.Connect(geometry.GetOutputPort("geometry"), split_geo.get_input_port())
    sig = {name: split_geo.get_output_port(i) for i, name in enumerate(("mtu_length", "mtu_velocity", "moment_arms"))}
    kwargs = {} if muscle_substeps is None else {"substeps": muscle_substeps}
    muscles = builder.AddNamedSystem("muscles", MuscleBank(period=period, **kwargs))
    builder.Connect(sig["mtu_length"], muscles.GetInputPort("mtu_length"))
    builder.Connect(sig["mtu_velocity"], muscles.GetInputPort("mtu_velocity"))
    split_mus = builder.AddNamedSystem("muscle_signals", Demultiplexer(len(SIGNALS) * N_MUSCLES, N_MUSCLES))
    builder.Connect(muscles.GetOutputPort("signals"), split_mus.get_input_port())
    sig.update({name: split_mus.get_output_port(i) for i, name in enumerate(SIGNALS)})
    torques = builder.AddNamedSystem("muscle_torques", MuscleTorques())
    builder.Connect(sig["moment_arms"], torques.GetInputPort("moment_arms"))
    builder.Connect(sig["force"], torques.GetInputPort("force"))
    limits = builder.AddNamedSystem("joint_limits", body_mod.JointLimits())
    builder.Connect(joints.get_output_port(), limits.GetInputPort("joint_state"))
    total = builder.AddNamedSystem("joint_torque", Adder(2, N_JOINTS))
    builder.Connect(torques.GetOutputPort("joint_torque"), total.get_input_port(0))
    builder.Connect(limits.GetOutputPort("joint_torque"), total.get_input_port(1))
    to_plant = builder.AddNamedSystem("torque_to_generalized_force", body.joint_torque_to_generalized_force())
    builder.Connect(total.get_output_port(), to_plant.get_input_port())
    builder.Connect(to_plant.get_output_port(), plant.get_applied_generalized_force_input_port())

    planner = builder.AddNamedSystem("planner", MinimumJerkPlanner(period=period))
    builder.Connect(joints.get_output_port(), planner.GetInputPort("joint_state"))
    builder.Connect(qdd.get_output_port(), planner.GetInputPort("joint_acceleration"))

    estimate = builder.AddNamedSystem("state_estimate", low_pass_filter(state_estimate_tau, 2 * N_JOINTS, period, state_estimate_x0))
    builder.Connect(joints.get_output_port(), estimate.get_input_port())
    ctrl_plant, ctrl = body_mod.make_controller_plant()
    inv_dyn = builder.AddNamedSystem(
        "inverse_dynamics", InverseDynamics(ctrl_plant, ctrl.q_joint_index, ctrl.v_joint_index, ctrl.trunk, body_mod.R_WM)
    )
    builder.Connect(estimate.get_output_port(), inv_dyn.GetInputPort("joint_state"))
    builder.Connect(planner.GetOutputPort("desired_acceleration"), inv_dyn.GetInputPort("desired_acceleration"))
    if force_distribution == "min_stimulation":  # capacity-weighted (walker.supraspinal.weighted_distribution)
        from .supraspinal.internal_model import AUTHORS_FIXED_ITERATIONS
        from .supraspinal.weighted_distribution import MinimumStimulationDistribution

        if distribution_exclude:
            raise ValueError("force_distribution = min_stimulation weights the muscles itself: no distribution_exclude")
        dist = builder.AddNamedSystem("force_distribution",
                                      MinimumStimulationDistribution(distribution_iterations or AUTHORS_FIXED_ITERATIONS))
        builder.Connect(sig["force_length"], dist.GetInputPort("force_length"))
        builder.Connect(sig["force_velocity"], dist.GetInputPort("force_velocity"))
    else:
        dist = builder.AddNamedSystem("force_distribution", ForceDistribution(force_distribution, distribution_iterations,
                                                                                distribution_exclude))
    demand = inv_dyn.GetOutputPort("joint_torque")
    lead = None
    lead_gain = np.broadcast_to(np.asarray(torque_lead, float), (N_JOINTS,))
    if np.any(lead_gain > 0):
        # phase lead on the torque demand, τ̃ + T_lead · DER_τf(τ̃) (τf = 2.5 ms): the inverse muscle
        # model treats activation as instantaneous, the muscles lag their stimulation by τ_A = 10 ms
        from .sensors.filters import filtered_derivative

        lead = builder.AddNamedSystem("torque_lead_derivative", filtered_derivative(TORQUE_LEAD_FILTER_TAU, N_JOINTS, period))
        builder.Connect(demand, lead.get_input_port())
        gain = builder.AddNamedSystem("torque_lead_gain", MatrixGain(np.diag(lead_gain)))
        builder.Connect(lead.get_output_port(), gain.get_input_port())
        led = builder.AddNamedSystem("torque_demand_with_lead", Adder(2, N_JOINTS))
        builder.Connect(demand, led.get_input_port(0))
        builder.Connect(gain.get_output_port(), led.get_input_port(1))
        demand = led.get_output_port()
    if limit_aware:
        # the internal model also predicts the soft-limit torques (§2.5) at its estimate, so the muscles
        # are asked only for the rest: τ̃_muscle = τ̃ − τ_limit(q̂, q̂̇) (the as-built model ignores them)
        est_limits = builder.AddNamedSystem("estimated_joint_limits", body_mod.JointLimits())
        builder.Connect(estimate.get_output_port(), est_limits.GetInputPort("joint_state"))
        minus = builder.AddNamedSystem("minus_estimated_limits", MatrixGain(-np.eye(N_JOINTS)))
        builder.Connect(est_limits.GetOutputPort("joint_torque"), minus.get_input_port())
        muscle_share = builder.AddNamedSystem("muscle_torque_demand", Adder(2, N_JOINTS))
        builder.Connect(demand, muscle_share.get_input_port(0))
        builder.Connect(minus.get_output_port(), muscle_share.get_input_port(1))
        builder.Connect(muscle_share.get_output_port(), dist.GetInputPort("joint_torque"))
    else:
        builder.Connect(demand, dist.GetInputPort("joint_torque"))
    builder.Connect(sig["moment_arms"], dist.GetInputPort("moment_arms"))
    inv_mus = builder.AddNamedSystem("inverse_muscle_model", InverseMuscleModel())
    builder.Connect(dist.GetOutputPort("muscle_force"), inv_mus.GetInputPort("muscle_force"))
    for name in ("force_length", "force_velocity", "fiber_length"):
        builder.Connect(sig[name], inv_mus.GetInputPort(name))

    reflex = builder.AddNamedSystem("stretch_reflex", StretchReflex(period=period))
    builder.Connect(inv_mus.GetOutputPort("descending_command"), reflex.GetInputPort("descending_command"))
    builder.Connect(sig["fiber_length"], reflex.GetInputPort("fiber_length"))
    builder.Connect(sig["fiber_velocity"], reflex.GetInputPort("fiber_velocity"))
    return _Core(joints, qdd, geometry, muscles, sig, torques, planner, estimate, inv_dyn, dist, inv_mus, reflex, lead)


def _log(builder, ports: dict, period: float) -> dict:
    loggers = {}
    for name, port in ports.items():
        lg = LogVectorOutput(port, builder, period)
        lg.set_name(f"log_{name}")
        loggers[name] = lg
    return loggers


def build_fixed_trunk(schedule, *, period: float = 1e-3, trunk_height: float = 1.5, muscle_substeps: int | None = None,
                      force_distribution: str = "as_built", log_period: float | None = None,
                      state_estimate_tau: float = STATE_ESTIMATE_TAU, distribution_iterations: int | None = None,
                      distribution_exclude=(), limit_aware: bool = False, torque_lead=0.0) -> FixedTrunkDiagram:
    """Fixed-trunk diagram driven by ``schedule``, a system with outputs ``target`` (24),
    ``phase`` (2) and ``swing_mask`` (8) (see :class:`walker.supraspinal.schedule.MovementSchedule`).

    ``period`` is the plant step and the period of every discrete block [s];
    ``state_estimate_tau`` the time constant of the internal model's state estimate
    (as built 0.01 s; 0 = undelayed by one period only). ``distribution_iterations``
    overrides the pseudo-inverse applications of ``force_distribution`` and
    ``distribution_exclude`` leaves muscles out of it (:class:`ForceDistribution`).
    ``limit_aware``: the internal model subtracts the soft-limit torques it predicts at its state
    estimate from the torques it asks of the muscles (not in the original). ``torque_lead`` [s]:
    a phase lead ``τ̃ + T·DER(τ̃)`` on the inverse-dynamics torques (0 = none, as built; a scalar
    or one T per joint).
    """
    builder = DiagramBuilder()
    body = body_mod.add_body(builder, time_step=period, fixed_trunk=True, trunk_position_model=(0.0, trunk_height, 0.0), ground=False)
    core = _add_core(builder, body, period, muscle_substeps=muscle_substeps, force_distribution=force_distribution,
                     state_estimate_tau=state_estimate_tau, distribution_iterations=distribution_iterations,
                     distribution_exclude=distribution_exclude, limit_aware=limit_aware, torque_lead=torque_lead)
    sched = builder.AddNamedSystem("schedule", schedule)
    for name in ("target", "phase", "swing_mask"):
        builder.Connect(sched.GetOutputPort(name), core.planner.GetInputPort(name))
    base = builder.AddNamedSystem("trunk_state", ConstantVectorSource(np.array([0.0, trunk_height, 0.0] + [0.0] * 9)))
    builder.Connect(base.get_output_port(), core.inv_dyn.GetInputPort("base_state"))
    # spinal: both legs under the swing stretch reflex
    builder.Connect(core.reflex.GetOutputPort("stimulation"), core.muscles.GetInputPort("stimulation"))

    loggers = _log(builder, {
        "joint_state": core.joints.get_output_port(),
        "desired_acceleration": core.planner.GetOutputPort("desired_acceleration"),
        "target": sched.GetOutputPort("target"),
        "desired_torque": core.inv_dyn.GetOutputPort("joint_torque"),
        "muscle_torque": core.torques.GetOutputPort("joint_torque"),
        "descending_command": core.inv_mus.GetOutputPort("descending_command"),
        "stimulation": core.reflex.GetOutputPort("stimulation"),
        "muscle_force": core.signals["force"],
        "activation": core.muscles.GetOutputPort("activation"),
    }, period if log_period is None else log_period)
    diagram = builder.Build()
    diagram.set_name("fixed_trunk_walker")
    return FixedTrunkDiagram(diagram, body, body.plant, core.muscles, core.reflex, core.planner, core.inv_mus, core.estimate,
                             loggers, period, trunk_height, core.torque_lead, core.inv_dyn, core.dist)


@dataclass
class WalkerDiagram:
    """The walking diagram and the handles to set, run and read it (see :func:`build_walker`)."""

    diagram: object
    body: object
    plant: object
    core: _Core
    fsm: object
    balance: object
    loggers: dict
    period: float
    #: the :class:`walker.body.perturbation.PushPulse` on the trunk (``build_walker(push=True)``), else None
    push: object = None

    def initialize(self, context, *, reflex_filters: str = "as_built", forward_speed: float | None = None,
                   udot_start: str = "zero"):
        """The walking initial state of MODEL_SPEC §2.9: mid-stride at 1.3 m/s, left foot down.

        ``forward_speed`` [m/s] replaces the forward component of the initial trunk velocity
        (1.3 m/s); every other state is as recorded (a perturbed start for robustness tests).

        ``reflex_filters``: ``"as_built"`` starts the stretch-reflex LPF(u) at the recorded
        ``init_des_left/right`` (an older formula, §2.9), ``"settled"`` at u(0).
        ``udot_start``: the u̇ filter at zero state (``"zero"``, as built: start-up spike) or at
        the LPF(u) start value (``"u0"``), :func:`reflex_udot_state0`.
        """
        q0 = set_walking_initial_plant_state(self.body, self.plant.GetMyMutableContextFromRoot(context), forward_speed)
        mc = self.core.muscles.GetMyMutableContextFromRoot(context)
        self.core.muscles.set_initial_state(mc, mtu_lengths(q0))
        l_ce0 = self.core.muscles.GetOutputPort("fiber_length").Eval(mc)
        v_ce0 = self.core.muscles.GetOutputPort("fiber_velocity").Eval(mc)
        if reflex_filters == "as_built":
            u0 = np.concatenate([mat_file("init_des_left"), mat_file("init_des_right")])
        elif reflex_filters == "settled":
            u0 = self.core.inv_mus.GetOutputPort("descending_command").Eval(self.core.inv_mus.GetMyContextFromRoot(context))
        else:
            raise ValueError(f"reflex_filters must be 'as_built' or 'settled', got {reflex_filters!r}")
        self.core.reflex.set_initial_state(self.core.reflex.GetMyMutableContextFromRoot(context), u0, l_ce0, v_ce0,
                                           reflex_udot_state0(udot_start, u0))


def check_contact_solver(contact_solver: str) -> None:
    """A clear error (:class:`walker.model.scenario.ScenarioError`) for a contact solver that walker
    does not know or the installed Drake lacks (:func:`walker.body.plant.check_contact_solver`)."""
    body_mod.check_contact_solver(contact_solver)


def state_estimate_initial(state_estimate_start: str) -> np.ndarray:
    """The internal model's state-estimate LPF at t = 0 (16; see :func:`build_walker`)."""
    if state_estimate_start == "as_built":
        x0 = np.concatenate([mat_file("init_q_del"), np.zeros(N_JOINTS)])
        x0[6:8] = 0.0
    elif state_estimate_start == "settled":
        x0 = np.concatenate([initial_joint_angles(), np.zeros(N_JOINTS)])
    else:
        raise ValueError(f"state_estimate_start must be 'as_built' or 'settled', got {state_estimate_start!r}")
    return x0


def set_walking_initial_plant_state(body, plant_context, forward_speed: float | None = None) -> np.ndarray:
    """The plant part of the walking initial state (MODEL_SPEC §2.9, :meth:`WalkerDiagram.initialize`):
    mid-stride, left foot down, trunk at 1.3 m/s (or ``forward_speed``). Returns the joint angles q0 (8)."""
    tr = raw()["initial_conditions"]["trunk"]
    q0 = initial_joint_angles()
    body.set_joint_state(plant_context, q0, np.zeros(N_JOINTS))
    R = RotationMatrix.MakeYRotation(tr["qY0"]) @ RotationMatrix.MakeZRotation(tr["qP0"]) @ RotationMatrix.MakeXRotation(tr["qR0"])
    v0 = list(tr["velocity_m_s"])
    if forward_speed is not None:
        v0[0] = float(forward_speed)
    body.set_trunk_state(plant_context, tr["position_m"], R, v0, tr["angular_velocity_world_rad_s"])
    return q0


def build_walker(*, period: float = 1e-3, contact_solver: str = body_mod.DEFAULT_CONTACT_SOLVER, muscle_substeps: int | None = None,
                 force_distribution: str = "as_built", params=None, log_period: float | None = None,
                 state_estimate_start: str = "as_built", step_duration: float | None = None,
                 double_support: float = 0.0, push: bool = False, ground: str = "half_space",
                 distribution_iterations: int | None = None) -> WalkerDiagram:
    """The walking model (MODEL_SPEC §1.2): free body on the ground, spinal and supraspinal layers.

    Signal flow in addition to :func:`build_fixed_trunk`::

        plant.state ─► Vestibular ─► LPF/DER ─► body sensors (13), world sensors (12)
        plant.state ─► ContactSensor ─► GaitStateMachine ─► phase, swing mask, left_stance, early
        body sensors, FSM ─► BalanceControl ─► swing-leg targets ─► MinimumJerkPlanner
        world sensors ─► InverseDynamics.base_state (trunk pose and velocity)
        muscle F, l_ce, body sensors ─► DelayedStanceReflexes (left, right: delays + law)
        DelayedStanceReflexes, StretchReflex, left_stance, trailing_stance ─► LegSelector ─► MuscleBank

    ``period``: plant and block period [s]; the stance-reflex delays are exact for the held
    signals of this period (:func:`walker.spinal.stance_reflexes.stance_delay_steps`).
    ``state_estimate_start``: ``"as_built"`` starts the internal model's q̂ at
    ``init_q_del`` with channels 7–8 (right knee, ankle) at 0 and q̂̇ = 0 (§2.9, §8 item 9),
    ``"settled"`` at q(0). ``step_duration``: the state machine's StepDur [s] (default 0.5 s,
    as built; :class:`walker.supraspinal.state_machine.GaitStateMachine`). ``double_support`` [s]: how long after a
    heel strike the trailing leg keeps its stance reflexes (0 as built). ``push``: add a
    :class:`walker.body.perturbation.PushPulse` at the trunk's COM (``applied_spatial_force``; no
    pulse until its parameter is set). ``distribution_iterations`` overrides the pseudo-inverse
    applications of ``force_distribution`` (:class:`ForceDistribution`).
    """
    check_contact_solver(contact_solver)
    x0 = state_estimate_initial(state_estimate_start)

    builder = DiagramBuilder()
    body = body_mod.add_body(builder, time_step=period, fixed_trunk=False, ground=True, contact_approximation=contact_solver,
                             ground_shape=ground)
    core = _add_core(builder, body, period, muscle_substeps=muscle_substeps, force_distribution=force_distribution,
                     state_estimate_tau=STATE_ESTIMATE_TAU, state_estimate_x0=x0,
                     distribution_iterations=distribution_iterations)
    vest = add_vestibular(builder, body, period)
    builder.Connect(vest.world_sensors, core.inv_dyn.GetInputPort("base_state"))
    contact = builder.AddNamedSystem("contact_sensor", ContactSensor(body))
    builder.Connect(body.plant.get_state_output_port(), contact.GetInputPort("state"))
    fsm = builder.AddNamedSystem("gait_state_machine", GaitStateMachine(period, STEP_DURATION if step_duration is None else step_duration,
                                                                         double_support))
    builder.Connect(contact.GetOutputPort("contact"), fsm.GetInputPort("contact"))
    balance = builder.AddNamedSystem("balance_control", BalanceControl(period, params=params))
    builder.Connect(vest.body_sensors, balance.GetInputPort("body_sensors"))
    builder.Connect(fsm.GetOutputPort("left_stance"), balance.GetInputPort("left_stance"))
    builder.Connect(fsm.GetOutputPort("early"), balance.GetInputPort("early"))
    builder.Connect(balance.GetOutputPort("target"), core.planner.GetInputPort("target"))
    builder.Connect(fsm.GetOutputPort("phase"), core.planner.GetInputPort("phase"))
    builder.Connect(fsm.GetOutputPort("swing_mask"), core.planner.GetInputPort("swing_mask"))

    stance = {}
    for leg in ("left", "right"):
        stance[leg] = add_stance_reflexes(
            builder, leg, period, muscle_force=core.signals["force"],
            fiber_length=core.signals["fiber_length"], body_sensors=vest.body_sensors,
            swing_stimulation=core.reflex.GetOutputPort("stimulation"), params=params,
        )
    selector = builder.AddNamedSystem("leg_selector", LegSelector())
    builder.Connect(stance["left"].GetOutputPort("stimulation"), selector.GetInputPort("stance_stimulation_left"))
    builder.Connect(stance["right"].GetOutputPort("stimulation"), selector.GetInputPort("stance_stimulation_right"))
    builder.Connect(core.reflex.GetOutputPort("stimulation"), selector.GetInputPort("swing_stimulation"))
    builder.Connect(fsm.GetOutputPort("left_stance"), selector.GetInputPort("left_stance"))
    builder.Connect(fsm.GetOutputPort("trailing_stance"), selector.GetInputPort("trailing_stance"))
    builder.Connect(selector.GetOutputPort("stimulation"), core.muscles.GetInputPort("stimulation"))

    loggers = _log(builder, {
        "plant_state": body.plant.get_state_output_port(),
        "contact": contact.GetOutputPort("contact"),
        "fsm_state": fsm.GetOutputPort("state"),
        "target": balance.GetOutputPort("target"),
        "desired_acceleration": core.planner.GetOutputPort("desired_acceleration"),
        "stimulation": selector.GetOutputPort("stimulation"),
        "muscle_force": core.signals["force"],
        "body_sensors": vest.body_sensors,
    }, period if log_period is None else log_period)
    pulse = None
    if push:
        pulse = builder.AddNamedSystem("push", PushPulse(body.trunk.index(), period))
        builder.Connect(pulse.GetOutputPort("spatial_force"), body.plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    diagram.set_name("walker")
    return WalkerDiagram(diagram, body, body.plant, core, fsm, balance, loggers, period, pulse)


def write_diagrams(out_dir) -> list:
    """Write Graphviz renderings of every diagram into ``out_dir``: ``NAME.dot`` and ``NAME.svg``.

    The ``.svg`` needs Graphviz's ``dot`` (Debian package ``graphviz``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    q0 = initial_joint_angles()
    sched = MovementSchedule([0.0], [0.5], [q0], np.ones(N_JOINTS))
    diagrams = {"fixed_trunk": build_fixed_trunk(sched).diagram, "walking": build_walker().diagram}
    written = []
    for name, diagram in diagrams.items():
        dot = diagram.GetGraphvizString(max_depth=1, options={"plant/split": "I/O"})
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
