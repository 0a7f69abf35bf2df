"""Walking-specific supraspinal blocks and body sensors (MODEL_SPEC §2.7, §2.10, §6.1–6.3).

* :class:`GaitStateMachine` -- the Stateflow chart of §6.1 (four global states);
* :class:`BalanceControl` -- gain scheduling (§6.2) and the swing-leg targets (§6.3),
  with the τ = 0.1 s target low-pass filters;
* :class:`Vestibular` / :func:`add_vestibular` -- the "Vestibular System" of §2.10 and
  its LPF_0.01 / DER_0.015 filter banks;
* :class:`ContactSensor` -- the foot contact flags of §2.7.

All blocks are discrete or stateless; the filters are the exact discretisations of
:mod:`walker.filters`. Model axes throughout (y up, x forward, z right; §2.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort, ValueProducer
from pydrake.systems.primitives import MatrixGain, Multiplexer

from .body import FOOT_CONTACT_POINTS, R_WM, Body
from .filters import filtered_derivative, low_pass_filter, lowpass_coefficient
from .params import LEGS, N_JOINTS, N_JOINTS_LEG, mat_file, raw, reflex_parameters
from .sensors import contact_flags_of, foot_sphere_heights, raw_sensors, sphere_heights_kernel, vestibular_kernel

_CONTROL = raw()["control"]
_FSM = _CONTROL["fsm"]
_FILTERS = _CONTROL["first_order_filters"]
_ANKLE = _CONTROL["planner"]["ankle_target"]

# --------------------------------------------------------------------------------------
# Finite state machine, §6.1
# --------------------------------------------------------------------------------------
#: FSM states (§6.1): 0 early right swing, 1 late right swing, 2 early left swing, 3 late left swing
STATE_NAMES = ("early_right_swing", "late_right_swing", "early_left_swing", "late_left_swing")
#: StepDur of the original [s]: early swing lasts 0.6·StepDur, the late-swing plan 0.4·StepDur
STEP_DURATION = float(_FSM["StepDur_s"])
#: time after which early swing turns into late swing [s] (StepDur·0.6)
EARLY_SWING_DURATION = float(_FSM["early_to_late_after_s"])
#: planner phase durations T_tot [s] (§6.4): early StepDur·0.6, late StepDur·0.4
PHASE_DURATION_EARLY = float(_FSM["early_swing_T_s"])
PHASE_DURATION_LATE = float(_FSM["late_swing_T_s"])


class GaitStateMachine(LeafSystem):
    """The walking state machine (MODEL_SPEC §6.1, paper "Behavioral organization").

    Transitions, checked once per period at the periodic update (``t`` = time in state):

    =========================  ==========================================  =========================
    from                       condition                                   to
    =========================  ==========================================  =========================
    0 early right swing        ``t ≥ 0.3 s`` (StepDur·0.6)                 1 late right swing
    1 late right swing         ``contact[right]`` (flag ∈ {0, 1}, > 0.5)   2 early left swing
    2 early left swing         ``t ≥ 0.3 s``                               3 late left swing
    3 late left swing          ``contact[left]``                           0 early right swing
    =========================  ==========================================  =========================

    It starts in State0 at t = 0 (left leg in stance just after left heel strike, §2.9).
    Contact during early swing is ignored; a contact that is already present when late
    swing begins ends it at the next update, i.e. late swing then lasts one period (one
    transition per chart execution, as in Stateflow). The timed transition fires at the
    first update with ``t ≥ 0.3 s − period/2`` (the half period absorbs float round-off),
    so on a 0.5 ms grid early swing lasts exactly 0.3 s; the original evaluated ``after()``
    at ode15s major steps, up to 10 ms late (§8 item 14).

    Discrete state (3): ``[FSM state 0..3, entry time of that state [s], phase id]``; the
    time in state is ``context time − entry time`` (:meth:`time_in_state`). The phase id
    counts the transitions, so it changes at every EarlyLate edge. Each output below is a
    further state group (:meth:`outputs_of`), written at every transition.

    ``step_duration`` [s] is the original's StepDur (0.5 s as built, the times above): early
    swing lasts 0.6·StepDur and the planner's phase durations are 0.6·StepDur (early) and
    0.4·StepDur (late). The paper calls the 0.3 s "chosen in an ad-hoc way"; a walking
    parameter set may re-tune it (``WalkScenario.step_duration_s``).

    Input ``contact`` (2): [left, right] foot contact flags (:class:`ContactSensor`).

    Outputs (functions of the state only -- no direct feedthrough):

    * ``phase`` (2): ``[phase id, T_tot]`` with T_tot = 0.3 s (early) / 0.2 s (late), the
      :class:`walker.supraspinal.MinimumJerkPlanner` convention;
    * ``left_stance`` (1): LeftRight = State0 ∨ State1 (1 ⇔ left leg stance, right swings);
    * ``early`` (1): EarlyLate = State0 ∨ State2 (1 ⇔ early swing);
    * ``swing_mask`` (8): 1 on the four joints of the swing leg;
    * ``state`` (1): the FSM state 0..3;
    * ``trailing_stance`` (1): 1 during the first ``double_support`` seconds after a heel
      strike, while the trailing (new swing) leg keeps its stance reflexes
      (:class:`walker.stance.LegSelector`); always 0 as built (``double_support = 0``: the
      trailing leg switches to swing control at once, MODEL_SPEC §8 item 12).
    """

    def __init__(self, period: float = 5e-4, step_duration: float = STEP_DURATION, double_support: float = 0.0):
        super().__init__()
        self.period = float(period)
        if not 0.2 <= step_duration <= 1.0:
            raise ValueError(f"step_duration = {step_duration} s is out of range: allowed [0.2, 1.0]")
        if not 0.0 <= double_support <= 0.6 * step_duration:
            raise ValueError(f"double_support = {double_support} s is out of range: allowed [0, {0.6 * step_duration:g}] "
                             f"(within early swing)")
        self.step_duration = float(step_duration)
        self.double_support = float(double_support)
        # as built StepDur = 0.5 s: 0.3 s early swing (and plan), 0.2 s late-swing plan
        scale = self.step_duration / STEP_DURATION
        self.early_swing_duration = EARLY_SWING_DURATION * scale
        self.phase_durations = (PHASE_DURATION_EARLY * scale, PHASE_DURATION_LATE * scale)
        self.contact_port = self.DeclareVectorInputPort("contact", 2)
        self._state_index = self.DeclareDiscreteState(np.zeros(3))
        # every output is a function of the FSM state alone, so each is kept as its own
        # discrete-state group, rewritten at each transition, and read by a C++ state port
        self._out_index = {name: self.DeclareDiscreteState(v) for name, v in self.outputs_of(0, 0.0).items()}
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.phase_port = self.DeclareStateOutputPort("phase", self._out_index["phase"])
        self.left_stance_port = self.DeclareStateOutputPort("left_stance", self._out_index["left_stance"])
        self.early_port = self.DeclareStateOutputPort("early", self._out_index["early"])
        self.swing_mask_port = self.DeclareStateOutputPort("swing_mask", self._out_index["swing_mask"])
        self.state_port = self.DeclareStateOutputPort("state", self._out_index["state"])
        self.trailing_stance_port = self.DeclareStateOutputPort("trailing_stance", self._out_index["trailing_stance"])

    def outputs_of(self, fsm_state: int, phase_id: float, trailing: bool = False) -> dict:
        """The six outputs (see the class docstring) in FSM state ``fsm_state``."""
        mask = np.zeros(N_JOINTS)
        swing = 1 if fsm_state < 2 else 0  # left stance -> right leg (index 1) swings
        mask[swing * N_JOINTS_LEG : (swing + 1) * N_JOINTS_LEG] = 1.0
        return {
            "phase": np.array([phase_id, self.phase_durations[0] if fsm_state % 2 == 0 else self.phase_durations[1]]),
            "left_stance": np.array([float(fsm_state < 2)]),
            "early": np.array([float(fsm_state % 2 == 0)]),
            "swing_mask": mask,
            "state": np.array([float(fsm_state)]),
            "trailing_stance": np.array([float(trailing)]),
        }

    # ---- state access ---------------------------------------------------------------------
    def time_in_state(self, context) -> float:
        """Time spent in the current FSM state at ``context``'s time [s]."""
        return context.get_time() - context.get_discrete_state(self._state_index).GetAtIndex(1)

    def set_state(self, context, fsm_state: int, time_in_state: float = 0.0, phase_id: float = 0.0) -> None:
        """Start in ``fsm_state`` (0..3) having spent ``time_in_state`` [s] in it already."""
        if fsm_state not in range(4):
            raise ValueError(f"FSM state must be 0..3, got {fsm_state}")
        context.SetDiscreteState(self._state_index, [float(fsm_state), context.get_time() - time_in_state, phase_id])
        for name, v in self.outputs_of(fsm_state, phase_id).items():
            context.SetDiscreteState(self._out_index[name], v)

    # ---- dynamics ------------------------------------------------------------------------
    @staticmethod
    def next_state(fsm_state: int, time_in_state: float, contact_left: bool, contact_right: bool, tol: float = 0.0,
                   early_swing_duration: float = EARLY_SWING_DURATION) -> int:
        """The transition function of §6.1 (pure; see the class table)."""
        if fsm_state % 2 == 0:  # early swing: leave on time only
            return fsm_state + 1 if time_in_state >= early_swing_duration - tol else fsm_state
        swing_contact = contact_right if fsm_state == 1 else contact_left
        return (fsm_state + 1) % 4 if swing_contact else fsm_state

    def _DoUpdate(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).get_value()
        s, t_entry, phase_id = int(round(x[0])), x[1], x[2]
        t = context.get_time()
        contact = self.contact_port.Eval(context)
        s_next = self.next_state(s, t - t_entry, contact[0] > 0.5, contact[1] > 0.5, tol=0.5 * self.period,
                                 early_swing_duration=self.early_swing_duration)
        if s_next != s:
            discrete_state.get_mutable_vector(self._state_index).SetFromVector([float(s_next), t, phase_id + 1.0])
            # a heel strike (late -> early) opens the double-support window of the trailing leg
            trailing = self.double_support > 0.0 and s_next % 2 == 0
            for name, v in self.outputs_of(s_next, phase_id + 1.0, trailing).items():
                discrete_state.get_mutable_vector(self._out_index[name]).SetFromVector(v)
        elif (context.get_discrete_state(self._out_index["trailing_stance"]).GetAtIndex(0) > 0.5
              and t - t_entry >= self.double_support - 0.5 * self.period):
            discrete_state.get_mutable_vector(self._out_index["trailing_stance"]).SetFromVector([0.0])


# --------------------------------------------------------------------------------------
# Balance control, §6.2 + §6.3
# --------------------------------------------------------------------------------------
#: time constant of the hip target LPFs [s] (paper Δt_balance, §8 item 1)
TARGET_TAU = float(_FILTERS["hip_pitch_target"]["tau"])
ANKLE_TARGET_ANGLE = float(_ANKLE["angle_rad"])
ANKLE_TARGET_VELOCITY = float(_ANKLE["velocity_rad_s"])
ANKLE_TARGET_ACCEL_EARLY = float(_ANKLE["accel_early_rad_s2"])
ANKLE_TARGET_ACCEL_LATE = float(_ANKLE["accel_late_rad_s2"])

# 13-vector body-frame sensor layout (§2.10)
D_LEFT, D_RIGHT, V_HEADING = 0, 3, 6  # first slot of d_L (3), d_R (3), v_h (3)
TRUNK_ROT_SAG, TRUNK_ROT_LAT, TRUNK_ROT_VEL_SAG, TRUNK_ROT_VEL_LAT = 9, 10, 11, 12


@njit(cache=True)
def balance_gains(early, p):
    """Gain scheduling of §6.2: ``(cd, cv, cd_lat, cv_lat, swh, swk)``.

    Early swing: ``(p42, p43, p44, p45, p50, p51)``; late: ``(p46, p47, p48, p49, p52, p53)``
    (p48 = 0.0155 as built; the paper's Table 3 says 0.30, §8 item 4). swh_lat = 0.
    """
    if early:
        return p[41], p[42], p[43], p[44], p[49], p[50]
    return p[45], p[46], p[47], p[48], p[51], p[52]


@njit(cache=True)
def balance_filter_inputs(sensors13, left_stance, early, p):
    r"""Inputs of the two τ = 0.1 s target filters (MODEL_SPEC §6.3, paper eqs. 1–2).

    .. math::

        \tilde\varphi_{sag} = swh + c_v v_{h,x} - c_d d_{S,x},\qquad
        \tilde\varphi_{lat} = c_{v,lat} v_{h,z} - c_{d,lat} d_{S,z}

        u_{HP} = \pi - \tilde\varphi_{sag} + \mathrm{TrunkRot_{sag}},\qquad
        u_{HR} = \tilde\varphi_{lat} + \mathrm{TrunkRot_{lat}}

    ``sensors13``: the filtered body-frame vector of §2.10 (d_L, d_R, v_h in m and m/s,
    heading frame; angles in rad); ``d_S`` = d of the stance leg (trunk COM minus stance
    ANKLE). Returns ``(u_HP, u_HR)`` [rad]; the hip-roll sign for the left swing leg is
    applied after the filter.
    """
    cd, cv, cd_lat, cv_lat, swh, _ = balance_gains(early, p)
    d = D_LEFT if left_stance else D_RIGHT  # d of the stance leg
    phi_sag = swh + cv * sensors13[V_HEADING] + cd * (-sensors13[d])
    phi_lat = 0.0 + cv_lat * sensors13[V_HEADING + 2] + cd_lat * (-sensors13[d + 2])
    return math.pi - phi_sag + sensors13[TRUNK_ROT_SAG], phi_lat + sensors13[TRUNK_ROT_LAT]


@njit(cache=True)
def swing_targets(hip_pitch, hip_roll, left_stance, early, p):
    """The planner's 24-vector target (§6.3) from the filtered hip targets.

    ``[angles 8, velocities 8, accelerations 8]``; swing-leg entries: hip pitch
    (θ̃_HP, 0, 0), hip roll (±θ̃_HR, 0, 0) with "−" for the LEFT swing leg, knee
    (swk, 0, 0), ankle (1.4 rad, 20 rad/s, 20 rad/s² early / 100 rad/s² late: hard-coded
    in the original, §8 item 6). Stance-leg entries are 0 (the planner masks them).
    Joint slots: :data:`walker.params.JOINTS` per leg, left leg first.
    """
    swk = balance_gains(early, p)[5]
    first = N_JOINTS_LEG if left_stance else 0  # the swing leg's hip pitch
    tgt = np.zeros(3 * N_JOINTS)
    tgt[first] = hip_pitch
    tgt[first + 1] = hip_roll if left_stance else -hip_roll
    tgt[first + 2] = swk
    tgt[first + 3] = ANKLE_TARGET_ANGLE
    tgt[N_JOINTS + first + 3] = ANKLE_TARGET_VELOCITY
    tgt[2 * N_JOINTS + first + 3] = ANKLE_TARGET_ACCEL_EARLY if early else ANKLE_TARGET_ACCEL_LATE
    return tgt


@njit(cache=True)
def _balance_step(x, a, sensors13, left_stance, early, p):
    u_hp, u_hr = balance_filter_inputs(sensors13, left_stance, early, p)
    return np.array([a * x[0] + (1.0 - a) * u_hp, a * x[1] + (1.0 - a) * u_hr])


class BalanceControl(LeafSystem):
    r"""Foot-placement balance law and swing-leg targets (MODEL_SPEC §6.2–6.3).

    Discrete state (2): the hip-pitch and hip-roll target filters ``LPF_0.1``, exact ZOH
    discretisation ``x_{k+1} = a x_k + (1 − a) u_k``, ``a = e^{−h/0.1}``, with ``u`` from
    :func:`balance_filter_inputs` (gains switched instantly by ``early``, d of the stance
    leg chosen by ``left_stance``). Initial state ``[init_angle_sag, init_angle_lat]`` =
    [2.2479419, −0.0744415] rad, which is exactly ``u`` at the initial sensors with the
    left leg in stance in early swing.

    Inputs: ``body_sensors`` (13, filtered, §2.10 order: d_L(3), d_R(3), v_h(3),
    TrunkRot_sag, TrunkRot_lat, TrunkRotVel_sag, TrunkRotVel_lat), ``left_stance`` (1),
    ``early`` (1) (flags > 0.5 = true, from :class:`GaitStateMachine`).

    Args:
        period: update period [s].
        params: p1..p53 (default the optimised set).
        initial_targets: filter state at t = 0 (default ``(init_angle_sag, init_angle_lat)``).

    Output ``target`` (24): :func:`swing_targets` of the filter state. Direct feedthrough
    from ``left_stance`` and ``early`` (which leg, which sign, knee and ankle targets switch
    at once, as in the original) but not from ``body_sensors`` (they act through the filter).
    """

    def __init__(self, period: float = 5e-4, params=None, initial_targets=None):
        super().__init__()
        self.period = float(period)
        self._p = np.array(reflex_parameters() if params is None else params, dtype=float)
        self._a = lowpass_coefficient(TARGET_TAU, self.period)
        if initial_targets is None:
            initial_targets = (float(mat_file("init_angle_sag")[0]), float(mat_file("init_angle_lat")[0]))
        self.body_sensors_port = self.DeclareVectorInputPort("body_sensors", 13)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.early_port = self.DeclareVectorInputPort("early", 1)
        self._state_index = self.DeclareDiscreteState(np.asarray(initial_targets, float))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.target_port = self.DeclareVectorOutputPort(
            "target", 3 * N_JOINTS, self._CalcTarget,
            prerequisites_of_calc={self.xd_ticket(), self.left_stance_port.ticket(), self.early_port.ticket()},
        )

    def _flags(self, context) -> tuple[bool, bool]:
        return self.left_stance_port.Eval(context)[0] > 0.5, self.early_port.Eval(context)[0] > 0.5

    def _DoUpdate(self, context, discrete_state):
        left_stance, early = self._flags(context)
        x = context.get_discrete_state(self._state_index).get_value()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            _balance_step(x, self._a, self.body_sensors_port.Eval(context), left_stance, early, self._p))

    def _CalcTarget(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(swing_targets(x[0], x[1], *self._flags(context), self._p))


# --------------------------------------------------------------------------------------
# Vestibular system, §2.10
# --------------------------------------------------------------------------------------
N_BODY_RAW = 11  # [d_L, d_R, v_h, TrunkRot_sag, TrunkRot_lat]
N_BODY = 13
N_WORLD = 12
SENSOR_TAU = float(_FILTERS["body_frame_sensors"]["tau"])  # 0.01 s
RATE_TAU = 0.015  # DER_0.015 of the trunk angles, §2.10 (s/(0.015 s + 1))


def _require_floating(body: Body, who: str) -> None:
    if body.fixed_trunk:
        raise ValueError(f"{who} needs a floating-trunk Body (add_body(fixed_trunk=False))")


class Vestibular(LeafSystem):
    """The "Vestibular System" of MODEL_SPEC §2.10: raw (unfiltered, undelayed) sensors.

    Input ``state`` (nq + nv): the plant state of a FLOATING-trunk :class:`Body`.
    Kinematics on a private plant context; formulas of :mod:`walker.sensors`.

    Outputs (model axes, m, m/s, rad, rad/s; direct feedthrough from ``state``):

    * ``raw_sensors`` (23): ``[body_sensors_raw, world_sensors_raw]``, the one port the
      walking diagram reads (C++ selections split it, :func:`add_vestibular`); the three
      below are its parts, for analysis:

    * ``body_sensors_raw`` (11): ``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat]``
      -- heading-frame trunk-COM-minus-ankle vectors, heading-frame trunk-COM velocity,
      trunk pitch (negative = forward lean) and roll (positive = right hip lower). These
      are the first 11 entries of §2.10's 13-vector; the two rates exist only as
      ``DER_0.015`` of the raw angles, so :func:`add_vestibular` appends them;
    * ``trunk_pitch_roll_raw`` (2): ``[TrunkRot_sag, TrunkRot_lat]``, the inputs of the rate
      filters;
    * ``world_sensors_raw`` (12): ``[p_T(3), v_T(3), ω_T(3), EulerXYZ(3)]``: trunk COM
      position, velocity, angular velocity (world axes) and intrinsic X-Y-Z Euler angles
      ``R_MT = Rx(a) Ry(b) Rz(c)``.
    """

    def __init__(self, body: Body):
        super().__init__()
        _require_floating(body, "Vestibular")
        self._body = body
        self._plant = body.plant
        self._ctx = body.plant.CreateDefaultContext()
        self._R_MW = np.ascontiguousarray(R_WM.matrix().T)
        self._hips = tuple(body.thigh_frames[leg] for leg in LEGS)
        self._ankles = tuple(body.foot_frames[leg] for leg in LEGS)
        self._chain = body.chain_constants()
        self.state_port = self.DeclareVectorInputPort("state", body.num_plant_states)
        cache = self.DeclareCacheEntry(
            "raw vestibular signals [body 11, world 12]",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(N_BODY_RAW + N_WORLD)), calc=self._CalcRaw),
            prerequisites_of_calc={self.state_port.ticket()},
        )
        self._cache = cache
        from_cache = {cache.ticket()}
        # computed directly, not through the cache: one callback per step instead of two
        self.raw_sensors_port = self.DeclareVectorOutputPort(
            "raw_sensors", N_BODY_RAW + N_WORLD, lambda c, o: o.SetFromVector(self.sensors(self.state_port.Eval(c))),
            prerequisites_of_calc={self.state_port.ticket()},
        )
        self.body_sensors_raw_port = self.DeclareVectorOutputPort(
            "body_sensors_raw", N_BODY_RAW, lambda c, o: o.SetFromVector(self._raw(c)[:N_BODY_RAW]),
            prerequisites_of_calc=from_cache,
        )
        self.trunk_pitch_roll_raw_port = self.DeclareVectorOutputPort(
            "trunk_pitch_roll_raw", 2, lambda c, o: o.SetFromVector(self._raw(c)[9:11]), prerequisites_of_calc=from_cache
        )
        self.world_sensors_raw_port = self.DeclareVectorOutputPort(
            "world_sensors_raw", N_WORLD, lambda c, o: o.SetFromVector(self._raw(c)[N_BODY_RAW:]),
            prerequisites_of_calc=from_cache,
        )

    def _raw(self, context) -> np.ndarray:
        return self._cache.Eval(context)

    def sensors(self, x) -> np.ndarray:
        """Plain-function form: ``[body 11, world 12]`` for plant state ``x`` (compiled
        kinematics, :func:`walker.sensors.vestibular_kernel`; equal to :meth:`sensors_drake`)."""
        return vestibular_kernel(np.asarray(x, float), *self._chain, self._R_MW)

    def sensors_drake(self, x) -> np.ndarray:
        """:meth:`sensors` with Drake's kinematics on a private plant context (reference)."""
        plant, ctx = self._plant, self._ctx
        plant.SetPositionsAndVelocities(ctx, x)
        trunk = self._body.trunk
        X_WT = trunk.EvalPoseInWorld(ctx)
        V_WT = trunk.EvalSpatialVelocityInWorld(ctx)
        RT = self._R_MW
        p_T = RT @ X_WT.translation()
        v_T = RT @ V_WT.translational()
        w_T = RT @ V_WT.rotational()
        R_MT = RT @ X_WT.rotation().matrix()
        p_HL, p_HR = (RT @ f.CalcPoseInWorld(ctx).translation() for f in self._hips)
        p_AL, p_AR = (RT @ f.CalcPoseInWorld(ctx).translation() for f in self._ankles)
        # compiled form of body_frame_sensors + euler_xyz_intrinsic (walker.sensors)
        return raw_sensors(p_T, v_T, w_T, R_MT, p_HL, p_HR, p_AL, p_AR)

    def _CalcRaw(self, context, value):
        value.get_mutable_value()[:] = self.sensors(self.state_port.Eval(context))


@dataclass
class VestibularSubsystems:
    """What :func:`add_vestibular` added; ``body_sensors`` / ``world_sensors`` are the
    filtered 13- / 12-vector output ports of §2.10."""

    vestibular: Vestibular
    rate_filter: object  # DER_0.015, 2 channels (C++ LinearSystem)
    body_mux: Multiplexer  # [raw 11, rates 2] -> 13
    body_filter: object  # LPF_0.01, 13 channels, IC init_sensor_body
    world_filter: object  # LPF_0.01, 12 channels, IC init_sensor_world

    @property
    def body_sensors(self) -> OutputPort:
        return self.body_filter.get_output_port()

    @property
    def world_sensors(self) -> OutputPort:
        return self.world_filter.get_output_port()


def add_vestibular(
    builder: DiagramBuilder, body: Body, period: float, *, rate_filter_start: str = "as_built", name: str = "vestibular"
) -> VestibularSubsystems:
    """Add :class:`Vestibular` with its filters, fed by ``body.plant``'s state (MODEL_SPEC §2.10).

    Signal flow (C++ selections and filters of :mod:`walker.filters`, period ``period``)::

        plant.state ─► Vestibular.raw_sensors (23) ─┬─ [0:11] body raw ──────────────────┐
                                                    ├─ [9:11] pitch, roll ─► DER_0.015 ─┴► Mux ─► LPF_0.01 (13) ─► body_sensors
                                                    └─ [11:23] world raw ─────────────────────► LPF_0.01 (12) ─► world_sensors

    i.e. TrunkRotVel = LPF_0.01(DER_0.015(raw angle)), the angles LPF_0.01(raw angle)
    (§8 item 20). LPF initial states: ``init_sensor_body`` (rates 0) and
    ``init_sensor_world``.

    Args:
        rate_filter_start: ``"as_built"`` -- DER filters at zero state (their first output is
            TrunkRot/0.015 ≈ −11 rad/s for the pitch, the reference start-up spike, §2.9);
            ``"settled"`` -- DER states at the initial angles of ``init_sensor_body`` (no spike).
        name: prefix of the added subsystems' names.
    """
    _require_floating(body, "add_vestibular")
    if rate_filter_start not in ("as_built", "settled"):
        raise ValueError(f"rate_filter_start must be 'as_built' or 'settled', got {rate_filter_start!r}")
    init_body, init_world = mat_file("init_sensor_body"), mat_file("init_sensor_world")
    vest = builder.AddSystem(Vestibular(body))
    vest.set_name(name)
    der = filtered_derivative(RATE_TAU, 2, period)
    der.set_name(f"{name}_trunk_rate_der_0.015s")
    if rate_filter_start == "settled":
        der.configure_default_state(init_body[TRUNK_ROT_SAG : TRUNK_ROT_LAT + 1].copy())
    builder.AddSystem(der)
    mux = builder.AddSystem(Multiplexer([N_BODY_RAW, 2]))
    mux.set_name(f"{name}_body_sensor_mux")
    lpf_body = low_pass_filter(SENSOR_TAU, N_BODY, period, init_body)
    lpf_body.set_name(f"{name}_body_sensors_lpf_0.01s")
    builder.AddSystem(lpf_body)
    lpf_world = low_pass_filter(SENSOR_TAU, N_WORLD, period, init_world)
    lpf_world.set_name(f"{name}_world_sensors_lpf_0.01s")
    builder.AddSystem(lpf_world)
    builder.Connect(body.plant.get_state_output_port(), vest.state_port)

    def select(first, size, what):
        M = np.zeros((size, N_BODY_RAW + N_WORLD))
        M[np.arange(size), first + np.arange(size)] = 1.0
        gain = builder.AddSystem(MatrixGain(M))
        gain.set_name(f"{name}_{what}")
        builder.Connect(vest.raw_sensors_port, gain.get_input_port())
        return gain.get_output_port()

    builder.Connect(select(TRUNK_ROT_SAG, 2, "trunk_pitch_roll_raw"), der.get_input_port())
    builder.Connect(select(0, N_BODY_RAW, "body_sensors_raw"), mux.get_input_port(0))
    builder.Connect(der.get_output_port(), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), lpf_body.get_input_port())
    builder.Connect(select(N_BODY_RAW, N_WORLD, "world_sensors_raw"), lpf_world.get_input_port())
    return VestibularSubsystems(vest, der, mux, lpf_body, lpf_world)


# --------------------------------------------------------------------------------------
# Contact sensor, §2.7
# --------------------------------------------------------------------------------------
class ContactSensor(LeafSystem):
    """Foot contact flags (MODEL_SPEC §2.7) from the contact-sphere heights.

    ``contact[leg] = 1`` iff any of the foot's 4 sphere centres is below the sphere radius
    (model y < r = 1e−5 m), i.e. the sphere's separation distance from the ground plane
    y = 0 (§2.1) is negative -- the Simscape flag, with no force threshold and no
    debouncing. This geometric test was chosen over the plant's ``contact_results`` port:
    it depends on positions only (contact results of a discrete plant depend on the
    applied forces, i.e. on the whole controller), is independent of the contact solver,
    and is exact for the model's flat ground. (For non-flat terrain, query the scene graph
    instead.)

    Input ``state`` (nq + nv): plant state. Output ``contact`` (2): [left, right] ∈ {0, 1}.
    Direct feedthrough from ``state``.
    """

    def __init__(self, body: Body):
        super().__init__()
        self._plant = body.plant
        self._ctx = body.plant.CreateDefaultContext()
        self._nq = body.plant.num_positions()
        self._feet = tuple(body.foot_frames[leg] for leg in LEGS)
        self._chain = None if body.fixed_trunk else body.chain_constants()
        self._points = FOOT_CONTACT_POINTS.T.copy()  # 3×4, foot frame
        self.radius = float(raw()["body"]["foot"]["contact_sphere"]["radius_m"])
        self._ground = float(raw()["contact"]["ground_top_y_m"])
        self.state_port = self.DeclareVectorInputPort("state", body.num_plant_states)
        self.contact_port = self.DeclareVectorOutputPort("contact", 2, self._CalcContact)

    def sphere_heights(self, x) -> np.ndarray:
        """2×4 sphere-centre heights above the ground [m] (model y) for plant state ``x``
        (compiled kinematics, :func:`walker.sensors.foot_sphere_heights`)."""
        if self._chain is None:
            return self.sphere_heights_drake(x)
        return foot_sphere_heights(np.asarray(x, float), *self._chain, self._points, self._ground)

    def sphere_heights_drake(self, x) -> np.ndarray:
        """:meth:`sphere_heights` with Drake's kinematics on a private plant context (reference)."""
        self._plant.SetPositions(self._ctx, np.asarray(x)[: self._nq])
        XL, XR = (f.CalcPoseInWorld(self._ctx) for f in self._feet)
        # Drake world z = model y (body.R_WM)
        return sphere_heights_kernel(XL.rotation().matrix(), XL.translation(), XR.rotation().matrix(), XR.translation(),
                                     self._points, self._ground)

    def flags(self, x) -> np.ndarray:
        """[left, right] contact flags for plant state ``x``."""
        return contact_flags_of(self.sphere_heights(x), self.radius)

    def _CalcContact(self, context, output):
        output.SetFromVector(self.flags(self.state_port.Eval(context)))
