"""Balance control (MODEL_SPEC §6.2–6.3): gain scheduling, the foot-placement law and the
swing-leg targets, with the τ = 0.1 s target low-pass filters (:class:`BalanceControl`).

Reads the filtered body-frame sensors (slots of :mod:`walker.sensors.layout`) and the state
machine's ``left_stance`` / ``early`` flags; writes the planner's 24-vector target. Model axes
(y up, x forward, z right; §2.1).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG, mat_file, raw, reflex_parameters
from ..sensors.filters import lowpass_coefficient
from ..sensors.layout import D_LEFT, D_RIGHT, N_BODY, TRUNK_ROT_LAT, TRUNK_ROT_SAG, V_HEADING

_CONTROL = raw()["control"]
_FILTERS = _CONTROL["first_order_filters"]
_ANKLE = _CONTROL["planner"]["ankle_target"]

#: time constant of the hip target LPFs [s] (paper Δt_balance, §8 item 1)
TARGET_TAU = float(_FILTERS["hip_pitch_target"]["tau"])
ANKLE_TARGET_ANGLE = float(_ANKLE["angle_rad"])
ANKLE_TARGET_VELOCITY = float(_ANKLE["velocity_rad_s"])
ANKLE_TARGET_ACCEL_EARLY = float(_ANKLE["accel_early_rad_s2"])
ANKLE_TARGET_ACCEL_LATE = float(_ANKLE["accel_late_rad_s2"])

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
    Joint slots: :data:`walker.model.params.JOINTS` per leg, left leg first.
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


@njit(cache=True)
def rotated_filter_inputs(sensors13, left_stance, early, p, delta):
    r"""The law's target-filter inputs with the leg direction turned from the balance frame into the hips'.

    The law (MODEL_SPEC §6.3, gains of :func:`balance_gains`) gives the swing
    leg's sagittal and lateral angles φ̃_sag, φ̃_lat in the balance frame (``sensors13`` = its
    :func:`walker.sensors.balance_frame.balance_sensors`; :mod:`walker.sensors.balance_frame`); the horizontal leg direction per unit height, ``(tan φ̃_sag, tan φ̃_lat)``,
    is expressed in the hips' axes, which are yawed LEFT by δ against the frame:

    .. math::

        X_h = X\cos\delta - Z\sin\delta,\quad Z_h = X\sin\delta + Z\cos\delta,\qquad
        u_{HP} = \pi - rctan X_h + \mathrm{TrunkRot_{sag}},\quad u_{HR} = rctan Z_h + \mathrm{TrunkRot_{lat}}

    (δ = 0 gives :func:`balance_filter_inputs` exactly up to rounding: the hip
    joints act in the hips' frame, so a leg aimed straight along the travel direction is a diagonal
    step for yawed hips).
    """
    cd, cv, cd_lat, cv_lat, swh, _ = balance_gains(early, p)
    d = D_LEFT if left_stance else D_RIGHT
    phi_sag = swh + cv * sensors13[V_HEADING] + cd * (-sensors13[d])
    phi_lat = 0.0 + cv_lat * sensors13[V_HEADING + 2] + cd_lat * (-sensors13[d + 2])
    X, Z = math.tan(phi_sag), math.tan(phi_lat)
    c, s = math.cos(delta), math.sin(delta)
    Xh, Zh = X * c - Z * s, X * s + Z * c
    return math.pi - math.atan(Xh) + sensors13[TRUNK_ROT_SAG], math.atan(Zh) + sensors13[TRUNK_ROT_LAT]


@njit(cache=True)
def rotated_balance_step(x, a, sensors13, left_stance, early, p, delta):
    """The two τ = 0.1 s target filters one period on with :func:`rotated_filter_inputs`."""
    u_hp, u_hr = rotated_filter_inputs(sensors13, left_stance, early, p, delta)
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
        frame: the law in a balance frame (:mod:`walker.sensors.balance_frame`, an extension): an input
            ``frame_yaw`` (1, δ [rad]) and the leg direction turned into the hips'
            (:func:`rotated_filter_inputs`); ``body_sensors`` is then the
            frame's ``balance_sensors``.

    Output ``target`` (24): :func:`swing_targets` of the filter state. Direct feedthrough
    from ``left_stance`` and ``early`` (which leg, which sign, knee and ankle targets switch
    at once, as in the original) but not from ``body_sensors`` (they act through the filter).
    """

    def __init__(self, period: float = 5e-4, params=None, initial_targets=None, frame: bool = False):
        super().__init__()
        self.period = float(period)
        self._p = np.array(reflex_parameters() if params is None else params, dtype=float)
        self._a = lowpass_coefficient(TARGET_TAU, self.period)
        if initial_targets is None:
            initial_targets = (float(mat_file("init_angle_sag")[0]), float(mat_file("init_angle_lat")[0]))
        self.body_sensors_port = self.DeclareVectorInputPort("body_sensors", N_BODY)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.early_port = self.DeclareVectorInputPort("early", 1)
        # the balance law's frame (walker.sensors.balance_frame, an extension): the hips' yaw against it
        self.frame_yaw_port = self.DeclareVectorInputPort("frame_yaw", 1) if frame else None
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
        if self.frame_yaw_port is not None:
            new = rotated_balance_step(x, self._a, self.body_sensors_port.Eval(context), left_stance, early, self._p,
                                       float(self.frame_yaw_port.Eval(context)[0]))
        else:
            new = _balance_step(x, self._a, self.body_sensors_port.Eval(context), left_stance, early, self._p)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(new)

    def _CalcTarget(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(swing_targets(x[0], x[1], *self._flags(context), self._p))
