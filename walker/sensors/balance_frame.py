r"""The balance law's frame (an extension beyond the original; default off = the hips' heading frame).

Why
---
The foot-placement law (MODEL_SPEC §6.3) reads ``d_S`` (trunk COM minus stance ankle) and ``v``
(trunk COM velocity) in the heading frame of §2.10, whose forward axis is perpendicular to the
line between the hip joints. The body has no hip yaw joint, so the trunk yaws with the stance
foot; when a pushed stance foot pivots on its contact spheres, the hip line turns by ψ and the
forward speed shows up as a fictitious lateral velocity ``v sin ψ``, which the law answers with a
crossover step (``results/push/drake-1.51-sap/diagnosis.md``). A human's heading estimate is not
the instantaneous pelvis line: vestibular and visual (optic-flow) cues give the direction of
travel, and the pelvis rotates about it by ±5–10° every stride without changing where the feet go.

The frame
---------
``balance_frame`` selects the forward axis ``x_b`` (horizontal, model axes: x forward, y up, z right):

* ``hips`` — the §2.10 heading frame, as built (no block, no state: this module is not used);
* ``com_velocity`` — the direction of the low-pass-filtered horizontal trunk-COM velocity
  (the direction of travel, what optic flow reports);
* ``filtered_hips`` — the direction of the low-pass-filtered forward axis of the hip line;
* ``limited_hips`` — the hips' own frame while their yaw ψ against the filtered trunk-COM velocity
  direction is within ±ψ_max (``balance_frame_max_yaw_deg``, default 20°: unperturbed walking stays
  within ±15°), held at ±ψ_max beyond: the as-built law in normal walking, no fictitious lateral
  velocity beyond ψ_max when a pushed stance foot pivots.

With the filtered reference ``f = LPF_τb(r)`` (``r = (v_T,x, v_T,z)`` or ``r = x_h``; exact
first-order discretisation, ``f(0) = (1, 0)``, the spec's start heading):

.. math::

    x_b = \frac{(f_x, 0, f_z)}{\lVert f\rVert},\quad y = (0, 1, 0),\quad z_b = x_b \times y = \frac{(-f_z, 0, f_x)}{\lVert f\rVert},
    \qquad R_b = [x_b;\ y;\ z_b]

(the same handedness as §2.10's ``R_h``: ``x_h = y × z_h``). The law then reads the forward and
lateral parts of ``d_L = R_b (p_T − p_AL)``, ``d_R = R_b (p_T − p_AR)`` and ``v_b = R_b v_T``, each
through the same LPF_0.01 as the body sensors (initial state = ``init_sensor_body``'s, since the
spec's start heading is the hips' heading). The vertical parts and the trunk angles
(``TrunkRot_sag``, ``TrunkRot_lat`` and rates, posture relative to the hips) are the body
sensors' unchanged, and so are the stance reflexes' inputs. So with the hips yawed LEFT by ψ against
a straight COM path, ``com_velocity`` gives ``v_b,z = 0`` where the hips' frame gives
``v_h,z = +|v| sin ψ`` (to the right; tested against this closed form).

State (8): ``[f_x, f_z, d_L,x, d_L,z, d_R,x, d_R,z, v_b,x, v_b,z]`` (the last six filtered).
:class:`BalanceFrame` is the block of the block diagram (sensors layer, between the vestibular
system and ``balance_control``); :mod:`walker.fused` runs the same kernels.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..body.kinematics import FOOT_ROWS, THIGH_ROWS, chain_kinematics, mat_vec
from ..body.plant import R_WM
from ..model.params import mat_file
from .filters import lowpass_coefficient
from .layout import D_LEFT, D_RIGHT, N_BODY, V_HEADING
from .vestibular import SENSOR_TAU

#: the choices of the scenario field ``balance_frame`` (index = the kernels' mode code)
BALANCE_FRAMES = ("hips", "com_velocity", "filtered_hips", "limited_hips")
#: default bound of ``limited_hips``: the hips' yaw against the travel direction that the frame follows [deg]
#: (unperturbed walking of the default set: up to ±15°, results/push/balance-frame/)
DEFAULT_MAX_YAW_DEG = 20.0
MAX_YAW_RANGE_DEG = (1.0, 90.0)
#: default time constant of the frame's reference filter [s] (about one stride)
DEFAULT_FRAME_TAU = 1.0
FRAME_TAU_RANGE = (0.01, 20.0)
STATE_SIZE = 8
#: :func:`frame_raw`'s vector: the reference (2), the six sensors, the hips' yaw δ against the frame
RAW_SIZE = 9
#: slots of the 13-vector body sensors that the frame replaces: d_L (x, z), d_R (x, z), v (x, z)
REPLACED = np.array([D_LEFT, D_LEFT + 2, D_RIGHT, D_RIGHT + 2, V_HEADING, V_HEADING + 2], dtype=np.int64)


def frame_mode(balance_frame: str) -> int:
    """The kernels' code of ``balance_frame`` (0 = ``hips``, as built); a clear error otherwise."""
    if balance_frame not in BALANCE_FRAMES:
        raise ValueError(f"balance_frame = {balance_frame!r}: allowed {', '.join(BALANCE_FRAMES)}")
    return BALANCE_FRAMES.index(balance_frame)


def check_frame_tau(tau: float) -> float:
    lo, hi = FRAME_TAU_RANGE
    if not lo <= float(tau) <= hi:
        raise ValueError(f"balance_frame_tau_s = {tau} is out of range: allowed [{lo}, {hi}] s")
    return float(tau)


def check_max_yaw(max_yaw_deg: float) -> float:
    lo, hi = MAX_YAW_RANGE_DEG
    if not lo <= float(max_yaw_deg) <= hi:
        raise ValueError(f"balance_frame_max_yaw_deg = {max_yaw_deg} is out of range: allowed [{lo}, {hi}] deg")
    return float(max_yaw_deg)


def initial_state() -> np.ndarray:
    """``[1, 0, init_sensor_body at REPLACED]``: the spec's start heading (+x) and the body sensors' LPF state."""
    s = np.empty(STATE_SIZE)
    s[0], s[1] = 1.0, 0.0
    s[2:] = mat_file("init_sensor_body")[REPLACED]
    return s


@njit(cache=True)
def frame_raw(mode, max_yaw, fx, fz, p_T, v_T, p_HL, p_HR, p_AL, p_AR):
    """``[r_x, r_z, d_L,x, d_L,z, d_R,x, d_R,z, v_b,x, v_b,z, δ]`` (9, unfiltered; model axes, m, m/s, rad).

    ``r``: the reference the frame filter follows (``mode`` 1: horizontal trunk-COM velocity;
    2: the hips' forward axis ``x_h = (z_h,z, −z_h,x)``); the six sensors are in the frame of
    the current filter state ``f = (fx, fz)`` (module docstring); δ = the yaw of the hips' forward
    axis against the frame (:func:`yaw_between`, positive = hips turned left). ``mode`` 3
    (``limited_hips``): ``f`` follows the trunk-COM velocity, the frame is the hips' while their yaw
    ψ against ``f`` is within ±``max_yaw`` [rad] and stops there: its forward axis is ``f`` turned
    left by clip(ψ, ±max_yaw), so δ = ψ − clip(ψ)."""
    out = np.empty(RAW_SIZE)
    dx, dz = p_HR[0] - p_HL[0], p_HR[2] - p_HL[2]
    nh = math.sqrt(dx * dx + dz * dz)
    hx, hz = dz / nh, -dx / nh  # the hips' forward axis x_h
    if mode == 1 or mode == 3:
        out[0], out[1] = v_T[0], v_T[2]
    else:
        out[0], out[1] = hx, hz
    n = math.sqrt(fx * fx + fz * fz)
    if n < 1e-12:  # a reference filter at rest (zero velocity for a long time): keep the hips' frame
        fx, fz, n = hx, hz, 1.0
    xx, xz = fx / n, fz / n  # x_b; z_b = (−xz, 0, xx)
    out[8] = math.atan2(-(xx * hz - xz * hx), xx * hx + xz * hz)
    if mode == 3:  # turn the frame left by clip(ψ): the hips' own frame inside the bound
        th = min(max(out[8], -max_yaw), max_yaw)
        c, s = math.cos(th), math.sin(th)
        xx, xz = xx * c + xz * s, -xx * s + xz * c
        out[8] = out[8] - th
    out[2] = xx * (p_T[0] - p_AL[0]) + xz * (p_T[2] - p_AL[2])
    out[3] = -xz * (p_T[0] - p_AL[0]) + xx * (p_T[2] - p_AL[2])
    out[4] = xx * (p_T[0] - p_AR[0]) + xz * (p_T[2] - p_AR[2])
    out[5] = -xz * (p_T[0] - p_AR[0]) + xx * (p_T[2] - p_AR[2])
    out[6] = xx * v_T[0] + xz * v_T[2]
    out[7] = -xz * v_T[0] + xx * v_T[2]
    return out


@njit(cache=True)
def frame_step(s, raw8, a_frame, a_sensor):
    """The state one period on: ``f ← a_b f + (1 − a_b) r``, the six sensors ``← a s + (1 − a) raw``."""
    out = np.empty(STATE_SIZE)
    for i in range(2):
        out[i] = a_frame * s[i] + (1.0 - a_frame) * raw8[i]
    for i in range(2, 8):
        out[i] = a_sensor * s[i] + (1.0 - a_sensor) * raw8[i]
    return out


@njit(cache=True)
def balance_sensors(body13, s):
    """The balance law's 13-vector: the body sensors with d_L, d_R, v (x, z) from the frame state ``s``."""
    out = body13.copy()
    out[D_LEFT], out[D_LEFT + 2], out[D_RIGHT], out[D_RIGHT + 2] = s[2], s[3], s[4], s[5]
    out[V_HEADING], out[V_HEADING + 2] = s[6], s[7]
    return out


@njit(cache=True)
def frame_raw_of_state(mode, max_yaw, s, x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB, R_MW):
    """:func:`frame_raw` of plant state ``x`` (compiled kinematics, model axes ``R_MW``)."""
    R, p, v, w = chain_kinematics(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)
    (hl, hr), (al, ar) = THIGH_ROWS, FOOT_ROWS
    return frame_raw(mode, max_yaw, s[0], s[1], mat_vec(R_MW, p[0]), mat_vec(R_MW, v), mat_vec(R_MW, p[hl]), mat_vec(R_MW, p[hr]),
                     mat_vec(R_MW, p[al]), mat_vec(R_MW, p[ar]))


def yaw_between(f, p_HL, p_HR) -> float:
    """Angle [rad] from the balance frame's forward axis ``f`` (x, z) to the hips' forward axis, about +y
    (positive = hips turned left of the frame, seen from above with x forward and z right)."""
    dx, dz = p_HR[0] - p_HL[0], p_HR[2] - p_HL[2]
    hx, hz = dz, -dx
    # rotation about +y takes x toward −z: angle of (hx, hz) relative to (fx, fz)
    return math.atan2(-(f[0] * hz - f[1] * hx), f[0] * hx + f[1] * hz)


class BalanceFrame(LeafSystem):
    """The balance law's frame (module docstring), a block of the sensors layer.

    Inputs ``state`` (the floating plant's state) and ``body_sensors`` (13, the vestibular system's
    filtered vector); outputs ``balance_sensors`` (13): ``body_sensors`` with d_L, d_R and v (x, z)
    in the balance frame (:func:`balance_sensors`, direct feedthrough from ``body_sensors`` only), and
    ``frame_yaw`` (1): δ, the hips' yaw against the frame [rad] (:func:`frame_raw`, feedthrough from
    ``state``), which :class:`walker.supraspinal.balance.BalanceControl` (``frame=True``) turns the leg by
    (:func:`walker.supraspinal.balance.rotated_filter_inputs`).
    Discrete state (8) advanced every ``period`` by :func:`frame_step` of :func:`frame_raw`.
    """

    def __init__(self, body, period: float, balance_frame: str, tau: float = DEFAULT_FRAME_TAU,
                 max_yaw_deg: float = DEFAULT_MAX_YAW_DEG):
        super().__init__()
        self.mode = frame_mode(balance_frame)
        if self.mode == 0:
            raise ValueError("balance_frame = 'hips' is the as-built frame: no BalanceFrame block")
        self.period = float(period)
        self.tau = check_frame_tau(tau)
        self.max_yaw = math.radians(check_max_yaw(max_yaw_deg))
        self.a_frame = lowpass_coefficient(self.tau, self.period)
        self.a_sensor = lowpass_coefficient(SENSOR_TAU, self.period)
        self._chain = body.chain_constants()
        self._R_MW = np.ascontiguousarray(R_WM.matrix().T)
        self.state_port = self.DeclareVectorInputPort("state", body.num_plant_states)
        self.body_sensors_port = self.DeclareVectorInputPort("body_sensors", N_BODY)
        self._xd = self.DeclareDiscreteState(initial_state())
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.DeclareVectorOutputPort("balance_sensors", N_BODY, self._CalcOut,
                                     prerequisites_of_calc={self.xd_ticket(), self.body_sensors_port.ticket()})
        self.DeclareVectorOutputPort("frame_yaw", 1, self._CalcYaw,
                                     prerequisites_of_calc={self.xd_ticket(), self.state_port.ticket()})

    def raw(self, x, s) -> np.ndarray:
        return frame_raw_of_state(self.mode, self.max_yaw, np.asarray(s, float), np.asarray(x, float), *self._chain, self._R_MW)

    def _DoUpdate(self, context, discrete_state):
        s = context.get_discrete_state(self._xd).get_value()
        raw8 = self.raw(self.state_port.Eval(context), s)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(frame_step(s, raw8, self.a_frame, self.a_sensor))

    def _CalcYaw(self, context, output):
        s = context.get_discrete_state(self._xd).get_value()
        output.SetFromVector(self.raw(self.state_port.Eval(context), s)[8:9])

    def _CalcOut(self, context, output):
        output.SetFromVector(balance_sensors(self.body_sensors_port.Eval(context), context.get_discrete_state(self._xd).get_value()))
