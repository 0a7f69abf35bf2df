"""Builder functions: the model's Simulink architecture as Drake diagrams.

Both builders compose one sub-diagram per layer (:data:`LAYERS`, the floors the data flow down:
``_sensor_layer`` → ``_supraspinal_layer`` → ``_spinal_layer`` → ``_muscle_layer`` → ``_body_layer``),
each with named exported ports, wired by name in ``_add_layers``; ``walker diagram`` draws the
layers (``diagrams/NAME.svg``) and the blocks inside them (``diagrams/NAME_blocks.svg``). The
handles of the returned dataclasses are the leaf blocks, reachable from a root context with
``GetMyContextFromRoot``; ``layers`` holds the sub-diagrams.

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, InputPort, LeafSystem, OutputPort, PortDataType
from pydrake.systems.primitives import (Adder, ConstantVectorSource, Demultiplexer, LinearSystem, LogVectorOutput, MatrixGain,
                                        PassThrough, VectorLogSink)

from .body import plant as body_mod
from .body.plant import Body
from .body.obstacles import ObstacleContactMonitor, add_obstacle_monitor
from .body.perturbation import PushPulse
from .model.params import N_JOINTS, N_MUSCLES, initial_joint_angles, mat_file, raw
from .muscles.equilibrium import equilibrium_muscle_state
from .muscles.mtu import (SIGNALS, MuscleBank, MuscleTorques, MusculoskeletalGeometry, StimulationMidpoint, moment_arm_matrix,
                          mtu_lengths)
from .sensors.contact import ContactSensor
from .sensors.filters import filtered_derivative, low_pass_filter
from .sensors.layout import N_BODY
from .sensors.balance_frame import BalanceFrame, check_frame_tau, frame_mode
from .sensors.vestibular import add_vestibular
from .spinal.leg_selector import LegSelector
from .spinal.stance_reflexes import add_stance_reflexes
from .spinal.stretch_reflex import StretchReflex
from .supraspinal.balance import BalanceControl
from .supraspinal.heading import HeadingControl
from .supraspinal.internal_model import (AUTHORS_FIXED_ITERATIONS, ForceDistribution, InverseDynamics, InverseMuscleModel,
                                         distribute_forces)
from .supraspinal.obstacle import ObstacleTargetOverride
from .supraspinal.planner import MinimumJerkPlanner
from .supraspinal.schedule import MovementSchedule
from .supraspinal.state_machine import STEP_DURATION, GaitStateMachine
from .supraspinal.weighted_distribution import MinimumStimulationDistribution

#: LPF time constant of the internal model's state estimate [s] (§1.3 q_delayed, §8 item 1)
STATE_ESTIMATE_TAU = float(raw()["control"]["first_order_filters"]["q_delayed"]["tau"])
#: time constant of the torque-lead derivative filter [s] (an option, not in the original)
TORQUE_LEAD_FILTER_TAU = 0.0025

#: what ``log=`` of the builders takes: ``"name.port"`` or the pair ``("name", "port")``, ``name`` a layer
#: (:data:`LAYERS`) or a block inside one (see :func:`build_walker`)
LogName = str | tuple[str, str]


@dataclass
class FixedTrunkDiagram:
    """The fixed-trunk diagram and the handles a user needs to set, run and read it (:func:`build_fixed_trunk`).

    ``diagram`` is None when the layers were added into a caller's builder (``builder=``): the caller
    builds it, and every handle (``initialize``, the loggers' ``FindLog``, a block's
    ``GetMyContextFromRoot``) takes the root context of the caller's diagram. ``inputs``: the free
    input ports (``applied_spatial_force``: the plant's external spatial forces, a list of
    ``ExternallyAppliedSpatialForce``; ``joint_torque``: 8 joint torques [N·m] added to the muscles'
    and joint limits', with ``external_torque=True``) -- the built diagram's exported ports, or, in a
    caller's builder, the body layer's ports to connect.
    """

    diagram: Diagram | None
    body: Body
    plant: MultibodyPlant
    muscles: MuscleBank
    reflex: StretchReflex
    planner: MinimumJerkPlanner
    inverse_muscle: InverseMuscleModel
    state_estimate: LinearSystem
    loggers: dict[str, VectorLogSink]
    period: float
    trunk_height: float
    torque_lead: LinearSystem | None = None
    inverse_dynamics: InverseDynamics | None = None
    #: :class:`ForceDistribution` or the capacity-weighted one
    distribution: LeafSystem | None = None
    #: the layer sub-diagrams (:data:`LAYERS`: name -> diagram) with their named ports
    layers: dict[str, Diagram] = field(default_factory=dict)
    #: every leaf block of the musculoskeletal layer and the swing-leg controller
    core: ControllerCore | None = None
    scene_graph: SceneGraph | None = None
    inputs: dict[str, InputPort] = field(default_factory=dict)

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
        x0 = np.concatenate([q0, qd0])
        if self.state_estimate.D().any():  # first-order hold: state = output − c·input, settled at the input
            x0 = x0 - self.state_estimate.D() @ x0
        sc.SetDiscreteState(x0)
        l_ce0 = self.muscles.GetOutputPort("fiber_length").Eval(mc)
        v_ce0 = self.muscles.GetOutputPort("fiber_velocity").Eval(mc)
        u0 = self.inverse_muscle.GetOutputPort("descending_command").Eval(self.inverse_muscle.GetMyContextFromRoot(context))
        self.reflex.set_initial_state(self.reflex.GetMyMutableContextFromRoot(context), u0, l_ce0, v_ce0,
                                      reflex_udot_state0(udot_start, u0))
        if "stimulation_midpoint" in [s.get_name() for s in self.layers["muscles"].GetSystems()]:
            held = self.layers["muscles"].GetSubsystemByName("stimulation_midpoint")
            S0 = self.reflex.GetOutputPort("stimulation").Eval(self.reflex.GetMyContextFromRoot(context))
            held.set_initial_state(held.GetMyMutableContextFromRoot(context), S0)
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
class ControllerCore:
    """Handles of the blocks inside the layers: leaf systems, reachable from a root context with
    ``GetMyContextFromRoot`` (the musculoskeletal layer and the swing-leg controller)."""

    #: plant state -> (q, q̇) of the 8 joints
    joints: MatrixGain
    #: plant v̇ -> q̈ of the 8 joints (the planner's input)
    qdd: MatrixGain
    geometry: MusculoskeletalGeometry
    muscles: MuscleBank
    torques: MuscleTorques
    planner: MinimumJerkPlanner
    #: the internal model's state estimate, LPF of (q, q̇)
    estimate: LinearSystem
    inv_dyn: InverseDynamics
    #: :class:`ForceDistribution` or the capacity-weighted one
    dist: LeafSystem
    inv_mus: InverseMuscleModel
    reflex: StretchReflex
    #: the torque-lead derivative filter (None without a lead); its state starts at τ̃(0)
    torque_lead: LinearSystem | None = None


#: the layers, in the order the data flow down the floors (MODEL_SPEC §1.2): one sub-diagram each
LAYERS = ("sensors", "supraspinal", "spinal", "muscles", "body")


def _build_layer(b: DiagramBuilder, name: str, log: Sequence[str]) -> Diagram:
    """Build a layer, first exporting every output ``block.port`` of ``log`` whose block is in it
    (not the layer's own name: those are its ports) under that name, for the loggers outside."""
    blocks = {s.get_name(): s for s in b.GetSystems()}
    for key in log:
        block, _, port = key.partition(".")
        if block != name and block in blocks and blocks[block].HasOutputPort(port):
            b.ExportOutput(blocks[block].GetOutputPort(port), key)
    d = b.Build()
    d.set_name(name)
    return d


def _pass(b: DiagramBuilder, name: str, size: int):
    """A named C++ pass-through whose input the layer exports as ``name``; returns its output port
    (for helpers that connect from an output port, e.g. :func:`add_vestibular`)."""
    pt = b.AddNamedSystem(name, PassThrough(size))
    b.ExportInput(pt.get_input_port(), name)
    return pt.get_output_port()


def _body_layer(period: float, *, fixed_trunk: bool, trunk_height: float = 1.5, contact_solver: str | None = None,
                ground: str = "half_space", push: bool = False, external_torque: bool = False, log: Sequence[str] = (),
                obstacles=(), foot_friction: float | None = None):
    """Body (MODEL_SPEC §2): plant and scene graph, soft joint limits, the joint-state selections and
    (``push``) the :class:`walker.body.perturbation.PushPulse` on the trunk; with ``obstacles``, the boxes
    (:mod:`walker.body.obstacles`) and their ``obstacle_monitor``.

    Inputs ``muscle_torque`` (8), ``joint_torque`` (8, added to it, ``external_torque``) and (without
    ``push``) ``applied_spatial_force``; outputs ``plant_state``, ``joint_state`` (16: q, q̇), ``joint_acceleration`` (8).
    Returns the layer and the ``body``, ``joint_state``, ``joint_acceleration`` and push blocks.
    """
    b = DiagramBuilder()
    if fixed_trunk:
        body = body_mod.add_body(b, time_step=period, fixed_trunk=True, trunk_position_model=(0.0, trunk_height, 0.0),
                                 ground=False)
    else:
        body = body_mod.add_body(b, time_step=period, fixed_trunk=False, ground=True, contact_approximation=contact_solver,
                                 ground_shape=ground, obstacles=obstacles, foot_friction=foot_friction)
    plant = body.plant
    if obstacles:
        add_obstacle_monitor(b, body, period)
    joints = b.AddNamedSystem("joint_state", body.joint_state_selector())
    b.Connect(plant.get_state_output_port(), joints.get_input_port())
    sel_acc = np.zeros((N_JOINTS, plant.num_velocities()))
    sel_acc[np.arange(N_JOINTS), body.v_joint_index] = 1.0
    qdd = b.AddNamedSystem("joint_acceleration", MatrixGain(sel_acc))
    b.Connect(plant.get_generalized_acceleration_output_port(), qdd.get_input_port())
    limits = b.AddNamedSystem("joint_limits", body_mod.JointLimits())
    b.Connect(joints.get_output_port(), limits.GetInputPort("joint_state"))
    total = b.AddNamedSystem("joint_torque", Adder(3 if external_torque else 2, N_JOINTS))
    b.Connect(limits.GetOutputPort("joint_torque"), total.get_input_port(1))
    to_plant = b.AddNamedSystem("torque_to_generalized_force", body.joint_torque_to_generalized_force())
    b.Connect(total.get_output_port(), to_plant.get_input_port())
    b.Connect(to_plant.get_output_port(), plant.get_applied_generalized_force_input_port())
    pulse = None
    if push:
        pulse = b.AddNamedSystem("push", PushPulse(body.trunk.index(), period))
        b.Connect(pulse.GetOutputPort("spatial_force"), plant.get_applied_spatial_force_input_port())
    b.ExportInput(total.get_input_port(0), "muscle_torque")
    if external_torque:
        b.ExportInput(total.get_input_port(2), "joint_torque")
    if not push:
        b.ExportInput(plant.get_applied_spatial_force_input_port(), "applied_spatial_force")
    b.ExportOutput(plant.get_state_output_port(), "plant_state")
    b.ExportOutput(joints.get_output_port(), "joint_state")
    b.ExportOutput(qdd.get_output_port(), "joint_acceleration")
    return _build_layer(b, "body", log), body, joints, qdd, pulse


def _muscle_layer(period: float, muscle_substeps, log: Sequence[str] = (), torque_hold: str = "start",
                  activation_hold: str = "start"):
    """Muscles (MODEL_SPEC §3): geometry, the 22 MTUs and their joint torques.

    Inputs ``joint_state`` (16), ``stimulation`` (22); outputs ``joint_torque`` (8), ``mtu_length``,
    ``mtu_velocity`` (22), ``moment_arms`` (8·22), ``activation`` and the :data:`walker.muscles.mtu.SIGNALS` (22 each).
    """
    b = DiagramBuilder()
    geometry = b.AddNamedSystem("musculoskeletal_geometry", MusculoskeletalGeometry())
    b.ExportInput(geometry.GetInputPort("joint_state"), "joint_state")
    # one Python output per block, split in C++ (each Python port costs a callback per step)
    split_geo = b.AddNamedSystem("geometry_signals", Demultiplexer([N_MUSCLES, N_MUSCLES, N_JOINTS * N_MUSCLES]))
    b.Connect(geometry.GetOutputPort("geometry"), split_geo.get_input_port())
    sig = {name: split_geo.get_output_port(i) for i, name in enumerate(("mtu_length", "mtu_velocity", "moment_arms"))}
    kwargs = {} if muscle_substeps is None else {"substeps": muscle_substeps}
    muscles = b.AddNamedSystem("muscles", MuscleBank(period=period, **kwargs))
    if activation_hold == "midpoint":  # the stimulation extrapolated to the middle of the period it is held
        held = b.AddNamedSystem("stimulation_midpoint", StimulationMidpoint(period))
        b.ExportInput(held.get_input_port(), "stimulation")
        b.Connect(held.get_output_port(), muscles.GetInputPort("stimulation"))
    elif activation_hold == "start":
        b.ExportInput(muscles.GetInputPort("stimulation"), "stimulation")
    else:
        raise ValueError(f"activation_hold must be 'start' or 'midpoint', got {activation_hold!r}")
    b.Connect(sig["mtu_length"], muscles.GetInputPort("mtu_length"))
    b.Connect(sig["mtu_velocity"], muscles.GetInputPort("mtu_velocity"))
    split_mus = b.AddNamedSystem("muscle_signals", Demultiplexer(len(SIGNALS) * N_MUSCLES, N_MUSCLES))
    b.Connect(muscles.GetOutputPort("signals"), split_mus.get_input_port())
    sig.update({name: split_mus.get_output_port(i) for i, name in enumerate(SIGNALS)})
    torques = b.AddNamedSystem("muscle_torques", MuscleTorques())
    b.Connect(sig["moment_arms"], torques.GetInputPort("moment_arms"))
    if torque_hold == "midpoint":  # F(t_k + h/2) to first order (walker.muscles.mtu.force_midpoint)
        b.Connect(muscles.GetOutputPort("force_midpoint"), torques.GetInputPort("force"))
    elif torque_hold == "start":
        b.Connect(sig["force"], torques.GetInputPort("force"))
    else:
        raise ValueError(f"torque_hold must be 'start' or 'midpoint', got {torque_hold!r}")
    b.ExportOutput(torques.GetOutputPort("joint_torque"), "joint_torque")
    for name, port in sig.items():
        b.ExportOutput(port, name)
    b.ExportOutput(muscles.GetOutputPort("activation"), "activation")
    return _build_layer(b, "muscles", log), geometry, muscles, torques


def _sensor_layer(body, period: float, *, state_estimate_tau: float, state_estimate_x0=None, trunk_height: float = 1.5,
                  state_estimate_hold: str = "zoh", log: Sequence[str] = (), balance_frame: tuple | None = None):
    """Sensors (MODEL_SPEC §1.3, §2.7, §2.10): the internal model's delayed joint state and, for the
    walking body, the vestibular system and the foot-contact flags; a welded trunk's pose is known.

    Inputs ``joint_state`` (16) and (walking) ``plant_state``; outputs ``joint_state_estimate`` (16),
    ``world_sensors`` (12; for a fixed trunk its constant pose) and (walking) ``body_sensors`` (13),
    ``contact`` (2) and, with ``balance_frame = (name, tau)`` (not ``hips``), ``balance_sensors`` (13, the
    balance law's input, :class:`walker.sensors.balance_frame.BalanceFrame`). Returns the layer and its
    state-estimate LPF.
    """
    b = DiagramBuilder()
    estimate = b.AddNamedSystem("state_estimate",
                                low_pass_filter(state_estimate_tau, 2 * N_JOINTS, period, state_estimate_x0,
                                                hold=state_estimate_hold))
    b.ExportInput(estimate.get_input_port(), "joint_state")
    b.ExportOutput(estimate.get_output_port(), "joint_state_estimate")
    if body.fixed_trunk:
        base = b.AddNamedSystem("trunk_state", ConstantVectorSource(np.array([0.0, trunk_height, 0.0] + [0.0] * 9)))
        b.ExportOutput(base.get_output_port(), "world_sensors")
        return _build_layer(b, "sensors", log), estimate
    state = _pass(b, "plant_state", body.num_plant_states)
    vest = add_vestibular(b, body, period, state=state)
    contact = b.AddNamedSystem("contact_sensor", ContactSensor(body))
    b.Connect(state, contact.GetInputPort("state"))
    b.ExportOutput(vest.body_sensors, "body_sensors")
    b.ExportOutput(vest.world_sensors, "world_sensors")
    b.ExportOutput(contact.GetOutputPort("contact"), "contact")
    if balance_frame is not None:  # the balance law's frame (extension; off = the hips' heading frame)
        frame = b.AddNamedSystem("balance_frame", BalanceFrame(body, period, *balance_frame))
        b.Connect(state, frame.GetInputPort("state"))
        b.Connect(vest.body_sensors, frame.GetInputPort("body_sensors"))
        b.ExportOutput(frame.GetOutputPort("balance_sensors"), "balance_sensors")
        b.ExportOutput(frame.GetOutputPort("frame_yaw"), "balance_frame_yaw")
    return _build_layer(b, "sensors", log), estimate


def _supraspinal_layer(period: float, *, force_distribution: str, distribution_iterations=None, distribution_exclude=(),
                       limit_aware: bool = False, torque_lead=0.0, schedule=None, fsm=None, balance=None,
                       planner_integration: str = "explicit", log: Sequence[str] = (), obstacle_override=None,
                       heading=None, plan_horizon: float = 0.0):
    """Supraspinal layer (MODEL_SPEC §6): the movement goals (a ``schedule`` for the fixed trunk,
    state machine + balance control for walking), the minimum-jerk planner and the internal model
    (inverse dynamics, force distribution, inverse muscle model).

    Inputs ``joint_state``, ``joint_acceleration``, ``joint_state_estimate``, ``base_state`` (12),
    ``moment_arms``, ``force_length``, ``force_velocity``, ``fiber_length`` and (walking)
    ``body_sensors``, ``contact``. Outputs ``descending_command`` (22), ``desired_acceleration``
    (8), ``desired_torque`` (8, τ̃ of the inverse dynamics), ``target`` (24) and (walking)
    ``left_stance``, ``trailing_stance``, ``fsm_state``. ``plan_horizon``: the planner's re-planning
    horizon past the end of its plan (:class:`MinimumJerkPlanner`; 0 = as built).
    """
    b = DiagramBuilder()
    planner = b.AddNamedSystem("planner", MinimumJerkPlanner(period=period, integration=planner_integration,
                                                             horizon=plan_horizon))
    b.ExportInput(planner.GetInputPort("joint_state"), "joint_state")
    b.ExportInput(planner.GetInputPort("joint_acceleration"), "joint_acceleration")
    if schedule is not None:
        goals = b.AddNamedSystem("schedule", schedule)
        for name in ("target", "phase", "swing_mask"):
            b.Connect(goals.GetOutputPort(name), planner.GetInputPort(name))
        target = goals.GetOutputPort("target")
    else:
        b.AddNamedSystem("gait_state_machine", fsm)
        b.AddNamedSystem("balance_control", balance)
        b.ExportInput(fsm.GetInputPort("contact"), "contact")
        b.ExportInput(balance.GetInputPort("body_sensors"), "body_sensors")
        if fsm.body_sensors_port is not None:  # the XcoM step timing (walker.supraspinal.step_timing)
            b.ConnectInput("body_sensors", fsm.body_sensors_port)
        b.Connect(fsm.GetOutputPort("left_stance"), balance.GetInputPort("left_stance"))
        b.Connect(fsm.GetOutputPort("early"), balance.GetInputPort("early"))
        if balance.frame_yaw_port is not None:
            b.ExportInput(balance.frame_yaw_port, "balance_frame_yaw")
        target = balance.GetOutputPort("target")
        if heading is not None:  # direction control (not in the original; paper Fig. 8): offset on the hip-roll target
            b.AddNamedSystem("heading_control", heading)
            b.Connect(target, heading.GetInputPort("target"))
            b.Connect(fsm.GetOutputPort("left_stance"), heading.GetInputPort("left_stance"))
            target = heading.GetOutputPort("target")
        if obstacle_override is not None:  # eq. (24) targets of scheduled steps (walker.supraspinal.obstacle)
            ov = b.AddNamedSystem("obstacle_override", ObstacleTargetOverride(obstacle_override))
            b.Connect(target, ov.GetInputPort("target"))
            for name in ("phase", "left_stance", "early"):
                b.Connect(fsm.GetOutputPort(name), ov.GetInputPort(name))
            target = ov.GetOutputPort("target")
        b.Connect(target, planner.GetInputPort("target"))
        b.Connect(fsm.GetOutputPort("phase"), planner.GetInputPort("phase"))
        b.Connect(fsm.GetOutputPort("swing_mask"), planner.GetInputPort("swing_mask"))
        if planner.early_port is not None:  # the late swing that does not freeze (MinimumJerkPlanner horizon)
            b.Connect(fsm.GetOutputPort("early"), planner.early_port)
        for name in ("left_stance", "trailing_stance"):
            b.ExportOutput(fsm.GetOutputPort(name), name)
        b.ExportOutput(fsm.GetOutputPort("state"), "fsm_state")
    ctrl_plant, ctrl = body_mod.make_controller_plant()
    inv_dyn = b.AddNamedSystem(
        "inverse_dynamics", InverseDynamics(ctrl_plant, ctrl.q_joint_index, ctrl.v_joint_index, ctrl.trunk, body_mod.R_WM))
    b.ExportInput(inv_dyn.GetInputPort("joint_state"), "joint_state_estimate")
    b.ExportInput(inv_dyn.GetInputPort("base_state"), "base_state")
    if heading is not None:  # the trunk heading: the world sensors' euler_y
        b.ConnectInput("base_state", heading.GetInputPort("world_sensors"))
    b.Connect(planner.GetOutputPort("desired_acceleration"), inv_dyn.GetInputPort("desired_acceleration"))
    if force_distribution == "min_stimulation":  # capacity-weighted (walker.supraspinal.weighted_distribution)
        if distribution_exclude:
            raise ValueError("force_distribution = min_stimulation weights the muscles itself: no distribution_exclude")
        dist = b.AddNamedSystem("force_distribution",
                                MinimumStimulationDistribution(distribution_iterations or AUTHORS_FIXED_ITERATIONS))
    else:
        dist = b.AddNamedSystem("force_distribution", ForceDistribution(force_distribution, distribution_iterations,
                                                                        distribution_exclude))
    demand = inv_dyn.GetOutputPort("joint_torque")
    lead = None
    lead_gain = np.broadcast_to(np.asarray(torque_lead, float), (N_JOINTS,))
    if np.any(lead_gain > 0):
        # phase lead on the torque demand, τ̃ + T_lead · DER_τf(τ̃) (τf = 2.5 ms): the inverse muscle
        # model treats activation as instantaneous, the muscles lag their stimulation by τ_A = 10 ms
        lead = b.AddNamedSystem("torque_lead_derivative", filtered_derivative(TORQUE_LEAD_FILTER_TAU, N_JOINTS, period))
        b.Connect(demand, lead.get_input_port())
        gain = b.AddNamedSystem("torque_lead_gain", MatrixGain(np.diag(lead_gain)))
        b.Connect(lead.get_output_port(), gain.get_input_port())
        led = b.AddNamedSystem("torque_demand_with_lead", Adder(2, N_JOINTS))
        b.Connect(demand, led.get_input_port(0))
        b.Connect(gain.get_output_port(), led.get_input_port(1))
        demand = led.get_output_port()
    if limit_aware:
        # the internal model also predicts the soft-limit torques (§2.5) at its estimate, so the muscles
        # are asked only for the rest: τ̃_muscle = τ̃ − τ_limit(q̂, q̂̇) (the as-built model ignores them)
        est_limits = b.AddNamedSystem("estimated_joint_limits", body_mod.JointLimits())
        b.ConnectInput("joint_state_estimate", est_limits.GetInputPort("joint_state"))
        minus = b.AddNamedSystem("minus_estimated_limits", MatrixGain(-np.eye(N_JOINTS)))
        b.Connect(est_limits.GetOutputPort("joint_torque"), minus.get_input_port())
        muscle_share = b.AddNamedSystem("muscle_torque_demand", Adder(2, N_JOINTS))
        b.Connect(demand, muscle_share.get_input_port(0))
        b.Connect(minus.get_output_port(), muscle_share.get_input_port(1))
        b.Connect(muscle_share.get_output_port(), dist.GetInputPort("joint_torque"))
    else:
        b.Connect(demand, dist.GetInputPort("joint_torque"))
    b.ExportInput(dist.GetInputPort("moment_arms"), "moment_arms")
    inv_mus = b.AddNamedSystem("inverse_muscle_model", InverseMuscleModel())
    b.Connect(dist.GetOutputPort("muscle_force"), inv_mus.GetInputPort("muscle_force"))
    for name in ("force_length", "force_velocity", "fiber_length"):
        b.ExportInput(inv_mus.GetInputPort(name), name)
    if force_distribution == "min_stimulation":  # the weights read the muscles' capacity too
        for name in ("force_length", "force_velocity"):
            b.ConnectInput(name, dist.GetInputPort(name))
    b.ExportOutput(inv_mus.GetOutputPort("descending_command"), "descending_command")
    b.ExportOutput(planner.GetOutputPort("desired_acceleration"), "desired_acceleration")
    b.ExportOutput(inv_dyn.GetOutputPort("joint_torque"), "desired_torque")
    b.ExportOutput(target, "target")
    return _build_layer(b, "supraspinal", log), planner, inv_dyn, dist, inv_mus, lead


def _spinal_layer(period: float, *, walking: bool, params=None, reflex_hold: str = "zoh", log: Sequence[str] = ()):
    """Spinal layer (MODEL_SPEC §4–5): the swing stretch reflex and (walking) both legs' delayed
    stance reflexes and the leg selector.

    Inputs ``descending_command``, ``fiber_length``, ``fiber_velocity`` (22 each) and (walking)
    ``muscle_force`` (22), ``body_sensors`` (13), ``left_stance``, ``trailing_stance``; outputs
    ``stimulation`` (22, to the muscles) and ``swing_stimulation`` (22, the stretch reflex's).
    Returns the layer and its stretch reflex.
    """
    b = DiagramBuilder()
    reflex = b.AddNamedSystem("stretch_reflex", StretchReflex(period=period, hold=reflex_hold))
    b.ExportInput(reflex.GetInputPort("descending_command"), "descending_command")
    b.ExportInput(reflex.GetInputPort("fiber_velocity"), "fiber_velocity")
    b.ExportOutput(reflex.GetOutputPort("stimulation"), "swing_stimulation")
    if not walking:  # both legs under the swing stretch reflex
        b.ExportInput(reflex.GetInputPort("fiber_length"), "fiber_length")
        b.ExportOutput(reflex.GetOutputPort("stimulation"), "stimulation")
        return _build_layer(b, "spinal", log), reflex
    fiber_length = _pass(b, "fiber_length", N_MUSCLES)
    b.Connect(fiber_length, reflex.GetInputPort("fiber_length"))
    muscle_force, body_sensors = _pass(b, "muscle_force", N_MUSCLES), _pass(b, "body_sensors", N_BODY)
    stance = {leg: add_stance_reflexes(b, leg, period, muscle_force=muscle_force, fiber_length=fiber_length,
                                       body_sensors=body_sensors, swing_stimulation=reflex.GetOutputPort("stimulation"),
                                       params=params)
              for leg in ("left", "right")}
    selector = b.AddNamedSystem("leg_selector", LegSelector())
    b.Connect(stance["left"].GetOutputPort("stimulation"), selector.GetInputPort("stance_stimulation_left"))
    b.Connect(stance["right"].GetOutputPort("stimulation"), selector.GetInputPort("stance_stimulation_right"))
    b.Connect(reflex.GetOutputPort("stimulation"), selector.GetInputPort("swing_stimulation"))
    b.ExportInput(selector.GetInputPort("left_stance"), "left_stance")
    b.ExportInput(selector.GetInputPort("trailing_stance"), "trailing_stance")
    b.ExportOutput(selector.GetOutputPort("stimulation"), "stimulation")
    return _build_layer(b, "spinal", log), reflex


def _connect(builder, src, dst, *names):
    """Connect the equally named exported ports ``src.NAME -> dst.NAME`` of two layers."""
    for name in names:
        builder.Connect(src.GetOutputPort(name), dst.GetInputPort(name))


def _add_layers(builder, period, *, fixed_trunk: bool, trunk_height: float = 1.5, contact_solver=None, ground="half_space",
                push: bool = False, muscle_substeps=None, force_distribution="as_built",
                state_estimate_tau=STATE_ESTIMATE_TAU, state_estimate_x0=None, distribution_iterations=None,
                distribution_exclude=(), limit_aware=False, torque_lead=0.0, schedule=None, fsm=None, balance=None,
                params=None, external_torque: bool = False, planner_integration: str = "explicit",
                log: Sequence[LogName] = (), obstacle_override=None, obstacles=(), heading=None, plan_horizon: float = 0.0,
                state_estimate_hold: str = "zoh", reflex_hold: str = "zoh", torque_hold: str = "start",
                activation_hold: str = "start", balance_frame=None, foot_friction=None):
    """One sub-diagram per layer (:data:`LAYERS`) in ``builder``, wired through their named ports.

    Returns the layers (name -> sub-diagram), the :class:`walker.body.plant.Body`, the leaf
    handles (:class:`ControllerCore`) and the push pulse (or None). ``log``: the names of
    :func:`build_walker`; each layer exports the outputs of its blocks among them.
    """
    log = [_log_key(name) for name in log]
    body_d, body, joints, qdd, pulse = _body_layer(period, fixed_trunk=fixed_trunk, trunk_height=trunk_height,
                                                   contact_solver=contact_solver, ground=ground, push=push,
                                                   external_torque=external_torque, log=log, obstacles=obstacles,
                                                   foot_friction=foot_friction)
    mus_d, geometry, muscles, torques = _muscle_layer(period, muscle_substeps, log, torque_hold=torque_hold,
                                                      activation_hold=activation_hold)
    sen_d, estimate = _sensor_layer(body, period, state_estimate_tau=state_estimate_tau, state_estimate_x0=state_estimate_x0,
                                    trunk_height=trunk_height, state_estimate_hold=state_estimate_hold, log=log,
                                    balance_frame=balance_frame)
    sup_d, planner, inv_dyn, dist, inv_mus, lead = _supraspinal_layer(
        period, force_distribution=force_distribution, distribution_iterations=distribution_iterations,
        distribution_exclude=distribution_exclude, limit_aware=limit_aware, torque_lead=torque_lead, schedule=schedule,
        fsm=fsm, balance=balance, planner_integration=planner_integration, log=log, obstacle_override=obstacle_override,
        heading=heading, plan_horizon=plan_horizon)
    spi_d, reflex = _spinal_layer(period, walking=not fixed_trunk, params=params, reflex_hold=reflex_hold, log=log)
    L = {}
    for name, d in zip(LAYERS, (sen_d, sup_d, spi_d, mus_d, body_d)):
        d.set_name(name)
        L[name] = builder.AddSystem(d)
    # down the floors: sensors -> supraspinal -> spinal -> muscles -> body, and the body's state back up
    _connect(builder, L["sensors"], L["supraspinal"], "joint_state_estimate")
    builder.Connect(L["sensors"].GetOutputPort("world_sensors"), L["supraspinal"].GetInputPort("base_state"))
    _connect(builder, L["supraspinal"], L["spinal"], "descending_command")
    _connect(builder, L["spinal"], L["muscles"], "stimulation")
    builder.Connect(L["muscles"].GetOutputPort("joint_torque"), L["body"].GetInputPort("muscle_torque"))
    _connect(builder, L["muscles"], L["supraspinal"], "moment_arms", "force_length", "force_velocity", "fiber_length")
    _connect(builder, L["muscles"], L["spinal"], "fiber_length", "fiber_velocity")
    _connect(builder, L["body"], L["sensors"], "joint_state")
    _connect(builder, L["body"], L["muscles"], "joint_state")
    _connect(builder, L["body"], L["supraspinal"], "joint_state", "joint_acceleration")
    if not fixed_trunk:
        _connect(builder, L["supraspinal"], L["spinal"], "left_stance", "trailing_stance")
        _connect(builder, L["sensors"], L["supraspinal"], "contact")
        builder.Connect(L["sensors"].GetOutputPort("body_sensors" if balance_frame is None else "balance_sensors"),
                        L["supraspinal"].GetInputPort("body_sensors"))
        if balance_frame is not None:
            _connect(builder, L["sensors"], L["supraspinal"], "balance_frame_yaw")
        _connect(builder, L["sensors"], L["spinal"], "body_sensors")
        builder.Connect(L["muscles"].GetOutputPort("force"), L["spinal"].GetInputPort("muscle_force"))
        _connect(builder, L["body"], L["sensors"], "plant_state")
    core = ControllerCore(joints, qdd, geometry, muscles, torques, planner, estimate, inv_dyn, dist, inv_mus, reflex, lead)
    return L, body, core, pulse


def _log(builder, ports: dict, period: float) -> dict:
    loggers = {}
    for name, port in ports.items():
        lg = LogVectorOutput(port, builder, period)
        lg.set_name(f"log_{name}")
        loggers[name] = lg
    return loggers


def _log_key(name: LogName) -> str:
    return f"{name[0]}.{name[1]}" if isinstance(name, tuple) else str(name)


def loggable_outputs(layers: dict[str, Diagram]) -> list[str]:
    """The names ``log=`` accepts: every layer's output ``layer.port`` (e.g. ``muscles.force``,
    ``spinal.stimulation``, ``body.plant_state``) and every vector output ``block.port`` of a block inside
    a layer (e.g. ``stretch_reflex.stimulation``, ``stance_reflexes_left.stimulation``, ``joint_torque.sum``,
    ``plant.state``); a block named like its layer (the ``muscles`` bank) is reached through the layer's ports."""
    names = set()
    for layer, d in layers.items():
        names.update(f"{layer}.{d.get_output_port(i).get_name()}" for i in range(d.num_output_ports())
                     if "." not in d.get_output_port(i).get_name())
        for block in d.GetSystems():
            if block.get_name() == layer:
                continue
            for i in range(block.num_output_ports()):
                port = block.get_output_port(i)
                if port.get_data_type() == PortDataType.kVectorValued and not port.get_name().startswith(_OTHER_INSTANCES):
                    names.add(f"{block.get_name()}.{port.get_name()}")
    return sorted(names)


#: the plant's per-model-instance ports of the (empty) world and default instances: not offered for logging
_OTHER_INSTANCES = ("WorldModelInstance_", "DefaultModelInstance_")


def add_named_logs(builder, layers: dict[str, Diagram], names: Sequence[LogName], period: float) -> dict[str, VectorLogSink]:
    """A ``VectorLogSink`` every ``period`` for each of ``names`` (``"name.port"`` or ``("name", "port")``,
    :func:`loggable_outputs`), keyed by ``"name.port"``; the layers were built with these names
    (:func:`_add_layers`), so a block's output is an output of its layer. An unknown name is a
    ``ValueError`` that lists the valid ones."""
    valid = loggable_outputs(layers)
    loggers = {}
    for name in names:
        key = _log_key(name)
        if key not in valid:
            raise ValueError(f"log: unknown output {key!r}; valid names (\"layer.port\" or \"block.port\"): {', '.join(valid)}")
        layer, _, port = key.partition(".")
        src = layers[layer].GetOutputPort(port) if layer in layers else next(
            d.GetOutputPort(key) for d in layers.values() if d.HasOutputPort(key))
        lg = LogVectorOutput(src, builder, period)
        lg.set_name(f"log_{key}")
        loggers[key] = lg
    return loggers


def finish_diagram(builder, own: bool, name: str, spatial_force: InputPort | None,
                   joint_torque: InputPort | None) -> tuple[Diagram | None, dict[str, InputPort]]:
    """``(diagram, inputs)``: with ``own`` builder, export the free inputs ``applied_spatial_force`` and
    ``joint_torque`` (those not None) and build the diagram ``name``; else (a caller's builder) no
    diagram and the subsystems' own free ports, for the caller to connect."""
    ports = {k: port for k, port in (("applied_spatial_force", spatial_force), ("joint_torque", joint_torque))
             if port is not None}
    if not own:
        return None, ports
    index = {k: builder.ExportInput(port, k) for k, port in ports.items()}
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram, {k: diagram.get_input_port(i) for k, i in index.items()}


def _free_inputs(body_layer: Diagram) -> tuple[InputPort | None, InputPort | None]:
    """The body layer's free inputs ``applied_spatial_force`` and ``joint_torque`` (None where it has none)."""
    return tuple(body_layer.GetInputPort(n) if body_layer.HasInputPort(n) else None
                 for n in ("applied_spatial_force", "joint_torque"))


def build_fixed_trunk(schedule, *, period: float = 1e-3, trunk_height: float = 1.5, muscle_substeps: int | None = None,
                      force_distribution: str = "as_built", log_period: float | None = None,
                      state_estimate_tau: float = STATE_ESTIMATE_TAU, distribution_iterations: int | None = None,
                      distribution_exclude=(), limit_aware: bool = False, torque_lead=0.0,
                      builder: DiagramBuilder | None = None, log: Sequence[LogName] = (),
                      external_torque: bool = False, planner_integration: str = "explicit",
                      state_estimate_hold: str = "zoh", reflex_hold: str = "zoh",
                      torque_hold: str = "start", activation_hold: str = "start") -> FixedTrunkDiagram:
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
    or one T per joint). ``planner_integration``: ``"explicit"`` (as built: the desired
    acceleration is the planner's state, one period behind the measured state) or ``"implicit"``
    (the integrator after this period's update, :class:`MinimumJerkPlanner`).
    ``state_estimate_hold``, ``reflex_hold``: ``"zoh"`` (as built) or ``"foh"``, the discretisation of the
    state estimate's and the stretch reflex's first-order filters (:func:`walker.sensors.filters.foh_coefficient`:
    the first-order hold follows the continuous filter, the zero-order hold lags it by h/2).
    ``activation_hold="midpoint"``: the muscles integrate the stimulation extrapolated to the middle of
    the period (:class:`walker.muscles.mtu.StimulationMidpoint`); ``torque_hold="midpoint"``: the plant
    holds the mid-period muscle force F + h/2·dF/dt (:func:`walker.muscles.mtu.force_midpoint`); as
    built ``"start"`` both (the values at the period's start).

    ``builder``: add the layers into this caller's ``DiagramBuilder`` instead of building a diagram
    (``diagram`` is then None; the caller connects ``inputs`` and builds). ``log``: further outputs to
    log by name, as :func:`build_walker`'s. ``external_torque``: a free input of 8 joint torques [N·m]
    added to the muscle and joint-limit torques.
    """
    own = builder is None
    if own:
        builder = DiagramBuilder()
    L, body, core, _ = _add_layers(builder, period, fixed_trunk=True, trunk_height=trunk_height, muscle_substeps=muscle_substeps,
                                   force_distribution=force_distribution, state_estimate_tau=state_estimate_tau,
                                   distribution_iterations=distribution_iterations, distribution_exclude=distribution_exclude,
                                   limit_aware=limit_aware, torque_lead=torque_lead, schedule=schedule,
                                   external_torque=external_torque, planner_integration=planner_integration, log=log,
                                   state_estimate_hold=state_estimate_hold, reflex_hold=reflex_hold, torque_hold=torque_hold,
                                   activation_hold=activation_hold)
    loggers = _log(builder, {
        "joint_state": L["body"].GetOutputPort("joint_state"),
        "desired_acceleration": L["supraspinal"].GetOutputPort("desired_acceleration"),
        "target": L["supraspinal"].GetOutputPort("target"),
        "desired_torque": L["supraspinal"].GetOutputPort("desired_torque"),
        "muscle_torque": L["muscles"].GetOutputPort("joint_torque"),
        "descending_command": L["supraspinal"].GetOutputPort("descending_command"),
        "stimulation": L["spinal"].GetOutputPort("stimulation"),
        "muscle_force": L["muscles"].GetOutputPort("force"),
        "activation": L["muscles"].GetOutputPort("activation"),
    }, period if log_period is None else log_period)
    loggers.update(add_named_logs(builder, L, log, period if log_period is None else log_period))
    diagram, inputs = finish_diagram(builder, own, "fixed_trunk_walker", *_free_inputs(L["body"]))
    return FixedTrunkDiagram(diagram, body, body.plant, core.muscles, core.reflex, core.planner, core.inv_mus, core.estimate,
                             loggers, period, trunk_height, core.torque_lead, core.inv_dyn, core.dist, L, core,
                             body.scene_graph, inputs)


@dataclass
class WalkerDiagram:
    """The walking diagram and the handles to set, run and read it (see :func:`build_walker`).

    ``diagram`` is None when the layers were added into a caller's builder (``builder=``): the caller
    builds it, and every handle (``initialize``, the loggers' ``FindLog``, a block's
    ``GetMyContextFromRoot``) takes the root context of the caller's diagram. ``inputs``: the free
    input ports -- ``applied_spatial_force`` (the plant's external spatial forces, a list of
    ``ExternallyAppliedSpatialForce``; taken by the push source with ``push=True``) and
    ``joint_torque`` (8 joint torques [N·m] added to the muscle and joint-limit torques, with
    ``external_torque=True``; the plant has no actuators, this is its actuation) -- the built
    diagram's exported ports, or, in a caller's builder, the body layer's ports to connect.
    Blocks not listed here: ``layers[name].GetSubsystemByName(block)``.
    """

    diagram: Diagram | None
    body: Body
    plant: MultibodyPlant
    core: ControllerCore
    fsm: GaitStateMachine
    balance: BalanceControl
    loggers: dict[str, VectorLogSink]
    period: float
    #: the :class:`walker.body.perturbation.PushPulse` on the trunk (``build_walker(push=True)``), else None
    push: PushPulse | None = None
    #: the layer sub-diagrams (:data:`LAYERS`: name -> diagram) with their named ports
    layers: dict[str, Diagram] = field(default_factory=dict)
    scene_graph: SceneGraph | None = None
    inputs: dict[str, InputPort] = field(default_factory=dict)
    #: the :class:`walker.body.obstacles.ObstacleContactMonitor` (``build_walker(obstacles=...)``), else None
    obstacle_monitor: ObstacleContactMonitor | None = None
    #: the direction control (``build_walker(heading_offset > 0)``) in the supraspinal layer, else None
    heading: HeadingControl | None = None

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
                 distribution_iterations: int | None = None, builder: DiagramBuilder | None = None,
                 log: Sequence[LogName] = (), external_torque: bool = False, obstacle_override=None,
                 obstacles=(), heading_offset: float = 0.0, heading_band: float = 0.0,
                 heading_target: float = 0.0, late_swing_horizon: float = 0.0, step_timing_min: float = 0.0,
                 step_timing_band: tuple[float, float] = (-0.03, 0.2), heading_law: str = "band", heading_gain: float = 0.0,
                 heading_rate_gain: float = 0.0, heading_rate_tau: float = 0.0, balance_frame: str = "hips",
                 balance_frame_tau: float = 1.0, balance_frame_max_yaw_deg: float = 20.0,
                 foot_friction: float | None = None) -> WalkerDiagram:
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

    ``builder``: add the layers into this caller's ``DiagramBuilder`` instead of building a diagram
    (``diagram`` is then None; the caller connects ``inputs`` and builds; one walker per builder).
    ``log``: further outputs to log every ``log_period`` by name, ``"name.port"`` or
    ``("name", "port")``: a layer's output (``"muscles.force"``, ``"spinal.stimulation"``,
    ``"supraspinal.desired_acceleration"``, ``"body.plant_state"``) or any block's inside a layer, by
    the block's name as ``walker diagram`` draws it (``"stretch_reflex.stimulation"``,
    ``"stance_reflexes_left.stimulation"``, ``"joint_torque.sum"``, ``"plant.state"``); keyed so in
    ``loggers``; an unknown name is an error that lists the valid ones (:func:`loggable_outputs`).
    ``external_torque``: a free input of 8 joint torques [N·m] added to the muscle and joint-limit
    torques (``inputs["joint_torque"]``).
    ``obstacle_override``: eq. (24) targets for the early swing of a scheduled lead step (and the trail
    step) (:func:`walker.supraspinal.obstacle.override_vector`), an
    :class:`walker.supraspinal.obstacle.ObstacleTargetOverride` block between ``balance_control`` and
    the planner in the supraspinal layer; None (default) = as built, no block. ``obstacles``: boxes
    welded to the world (:class:`walker.body.obstacles.ObstacleBox`), colliding with the feet and
    shanks (:func:`walker.body.plant.add_body`), and the body layer's ``obstacle_monitor``; none by default.
    ``heading_offset`` [rad] > 0 adds the direction control
    :class:`walker.supraspinal.heading.HeadingControl` between the balance control and the planner
    (band half-width ``heading_band`` and desired heading ``heading_target`` [rad]; the world
    sensors' heading -> hip-roll offset); 0 (default) = as built, no such block.
    ``late_swing_horizon`` [s] > 0: a swing that outlasts its plan keeps re-planning to the current
    target with this remaining time (:func:`walker.supraspinal.minjerk.receding_update`; an
    extension); 0 (default) = as built, the command is 0 once the plan has expired.
    ``step_timing_min`` [s] > 0: early swing also ends after this time once the lateral XcoM is
    outside ``step_timing_band`` [m] (:mod:`walker.supraspinal.step_timing`; an extension); 0 = as built.
    ``heading_law``: ``"band"`` (the paper's on/off law, as built) or ``"proportional"`` (saturated at
    ``heading_offset``, gain ``heading_gain`` [rad/rad], damping ``heading_rate_gain`` [s] on the turn
    rate, the DER of time constant ``heading_rate_tau`` [s] of the heading, or the sensed yaw rate at 0).
    ``balance_frame`` (``hips`` = as built, ``com_velocity``, ``filtered_hips``, ``limited_hips``),
    ``balance_frame_tau`` [s] and ``balance_frame_max_yaw_deg`` (``limited_hips``):
    the frame of the foot-placement law's d and v (:mod:`walker.sensors.balance_frame`, an extension; a
    ``balance_frame`` block in the sensors layer feeds ``balance_control``; ``hips``: no such block).
    ``foot_friction``: the foot-ground friction coefficient (an option beyond the spec,
    :func:`walker.body.plant.ground_proximity_properties`; None = as built, 0.8).
    """
    check_contact_solver(contact_solver)
    x0 = state_estimate_initial(state_estimate_start)

    own = builder is None
    if own:
        builder = DiagramBuilder()
    fsm = GaitStateMachine(period, STEP_DURATION if step_duration is None else step_duration, double_support,
                           step_timing_min, step_timing_band)
    frame = None if frame_mode(balance_frame) == 0 else (balance_frame, check_frame_tau(balance_frame_tau),
                                                         balance_frame_max_yaw_deg)
    balance = BalanceControl(period, params=params, frame=frame is not None)
    heading = HeadingControl(heading_offset, heading_band, heading_target, law=heading_law, gain=heading_gain,
                             rate_gain=heading_rate_gain, rate_tau=heading_rate_tau,
                             period=period) if heading_offset > 0.0 else None
    L, body, core, pulse = _add_layers(builder, period, fixed_trunk=False, contact_solver=contact_solver, ground=ground,
                                       push=push, muscle_substeps=muscle_substeps, force_distribution=force_distribution,
                                       state_estimate_x0=x0, distribution_iterations=distribution_iterations, fsm=fsm,
                                       balance=balance, params=params, external_torque=external_torque, log=log,
                                       obstacle_override=obstacle_override, obstacles=obstacles, heading=heading,
                                       plan_horizon=late_swing_horizon, balance_frame=frame, foot_friction=foot_friction)
    loggers = _log(builder, {
        "plant_state": L["body"].GetOutputPort("plant_state"),
        "contact": L["sensors"].GetOutputPort("contact"),
        "fsm_state": L["supraspinal"].GetOutputPort("fsm_state"),
        "target": L["supraspinal"].GetOutputPort("target"),
        "desired_acceleration": L["supraspinal"].GetOutputPort("desired_acceleration"),
        "stimulation": L["spinal"].GetOutputPort("stimulation"),
        "muscle_force": L["muscles"].GetOutputPort("force"),
        "body_sensors": L["sensors"].GetOutputPort("body_sensors"),
    }, period if log_period is None else log_period)
    loggers.update(add_named_logs(builder, L, log, period if log_period is None else log_period))
    diagram, inputs = finish_diagram(builder, own, "walker", *_free_inputs(L["body"]))
    monitor = L["body"].GetSubsystemByName("obstacle_monitor") if obstacles else None
    return WalkerDiagram(diagram, body, body.plant, core, fsm, balance, loggers, period, pulse, L, body.scene_graph, inputs,
                         monitor, heading)


def write_diagrams(out_dir) -> list:
    """Write Graphviz renderings of every diagram into ``out_dir``: ``NAME.dot`` / ``NAME.svg`` show
    the layers (:data:`LAYERS`) with their named ports and the signals between them,
    ``NAME_blocks.dot`` / ``.svg`` also the blocks inside each layer.

    The ``.svg`` needs Graphviz's ``dot`` (Debian package ``graphviz``).
    """
    exe = shutil.which("dot")
    if exe is None:
        raise RuntimeError("Graphviz 'dot' not found: install it (apt-get install graphviz) to render .svg files")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    q0 = initial_joint_angles()
    sched = MovementSchedule([0.0], [0.5], [q0], np.ones(N_JOINTS))
    diagrams = {"fixed_trunk": build_fixed_trunk(sched).diagram, "walking": build_walker().diagram}
    written = []
    for base, diagram in diagrams.items():
        for name, depth in ((base, 1), (f"{base}_blocks", 2)):
            dot = diagram.GetGraphvizString(max_depth=depth, options={"plant/split": "I/O"})
            p = out / f"{name}.dot"
            p.write_text(dot)
            written.append(p)
            svg = out / f"{name}.svg"
            subprocess.run([exe, "-Tsvg", str(p), "-o", str(svg)], check=True)
            written.append(svg)
    return written
