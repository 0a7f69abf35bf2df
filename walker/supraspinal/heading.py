r"""Direction control (paper "Direction and speed control", Fig. 8; MODEL_SPEC §7.1): a constant
offset on the swing leg's hip-roll target while the trunk heading is outside a band around the
desired heading (:class:`HeadingControl`). Not in the authors' Simulink model; default off.

The law
-------
With the trunk heading ψ (yaw about the vertical, positive = turning LEFT, counter-clockwise seen
from above; the sensed ``euler_y`` of the world sensors, MODEL_SPEC §2.10), the desired heading
ψ_d, the band half-width b and the offset magnitude Δ ≥ 0 [rad]:

.. math::

    e = \mathrm{wrap}(\psi_d - \psi) \in (-\pi, \pi],\qquad
    \delta = \begin{cases} 0 & |e| \le b \\ \Delta\,\mathrm{sgn}(e) & |e| > b \end{cases}

δ > 0 asks for a left turn. It is added to the balance module's lateral hip-roll target
θ̃_HR (MODEL_SPEC §6.3: the rightward swing-leg angle before the per-leg sign, "+" for the right
swing leg, "−" for the left), as :data:`LEFT_TURN_LATERAL` · δ, i.e. in joint angles
(abduction-positive, both legs)

.. math::

    \theta_{HR,\,right\ swing} \mathrel{+}= \sigma\,\delta,\qquad
    \theta_{HR,\,left\ swing} \mathrel{-}= \sigma\,\delta,\qquad \sigma = \text{LEFT\_TURN\_LATERAL}

so every swing foot is placed the same way sideways (in the walker's frame) while the heading is
out of the band. The sign σ is the one that makes δ > 0 turn the walker left, found by
simulation (default set, 15-s walks toward +30°, band 2°): with the opposite sign (σ = +1, every
swing foot placed further RIGHT) offsets of 0.015 and 0.03 rad turned the walker RIGHT at 6–7°/s,
away from the target, without end (−90° after 14 s). So σ = −1: to turn left the swing foot is
placed further LEFT (the right swing leg adducted, the left one abducted), and the walk bends
toward the side it steps to (``results/turn/``). The offset acts
after the balance module's τ = 0.1 s target filters (a step in the target, smoothed by the
minimum-jerk planner), the paper's "constant offset value added to the hip roll target".

The proportional law (option ``law = "proportional"``, beyond the paper)
-------------------------------------------------------------------------
The band law above (the paper's, MODEL_SPEC §7.1, as built) is on/off; the heading answers the
offset 2–4 s late, so it overshoots and swings (README "Direction"). The option replaces δ by a
saturated proportional-derivative law on the same target:

.. math::

    \delta = \mathrm{sat}_{\Delta}\big(K_\psi\, e - K_{\dot\psi}\, \dot\psi_f\big),\qquad
    \mathrm{sat}_{\Delta}(x) = \min(\max(x, -\Delta), \Delta)

with the gain K_ψ [rad of hip roll per rad of heading error], the damping K_ψ̇ [rad per rad/s,
i.e. s] on the turn rate ψ̇_f (positive = turning left, so a left turn under way lowers a left
command) and the saturation Δ (``offset``, the band law's magnitude). The turn rate is the
filtered derivative of the heading, DER_τ = s/(τ s + 1) in the form of the vestibular DER_0.015
(MODEL_SPEC §2.10): state x, x_{k+1} = a x_k + (1 − a) ψ_k, a = exp(−h/τ), output
ψ̇_f = (ψ − x)/τ (a state of one number, started at the initial heading, so ψ̇_f(0) = 0); with
τ = 0 it is the sensed trunk angular velocity about the vertical (world sensor ``w_T_y``,
positive = left, LPF 0.01 s) instead. τ ≈ a stride averages out most of the trunk's yaw swing
within the gait cycle (whose rate is up to ±0.5 rad/s); the band b is not used by this law.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG, mat_file
from ..sensors.filters import lowpass_coefficient
from ..sensors.layout import N_WORLD, WORLD_SENSOR_NAMES

#: slot of the trunk heading ψ in the world sensors (intrinsic X-Y-Z Euler angle about the vertical)
HEADING_SLOT = WORLD_SENSOR_NAMES.index("euler_y")
#: slot of the trunk's angular velocity about the vertical (model y, positive = turning left)
YAW_RATE_SLOT = WORLD_SENSOR_NAMES.index("w_T_y")
#: the direction-control laws (module docstring): the paper's band law (as built) and the proportional option
LAWS = ("band", "proportional")
#: sign of the lateral (rightward, pre-leg-sign) hip-roll offset that turns the walker LEFT
LEFT_TURN_LATERAL = -1.0
#: slot of the hip roll in a leg's joints (walker.model.params.JOINTS)
_HIP_ROLL = 1


def initial_heading() -> float:
    """The world sensors' heading at t = 0 [rad] (their filter's initial state, ``init_sensor_world``,
    MODEL_SPEC §2.9): the turn-rate filter's start, so that ψ̇_f(0) = 0."""
    return float(mat_file("init_sensor_world")[HEADING_SLOT])


@njit(cache=True)
def wrap_angle(a):
    """``a`` wrapped to (−π, π] [rad]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def heading_offset(heading, desired, offset, band):
    """δ of the module docstring [rad]: 0 inside the band ``|wrap(desired − heading)| <= band``,
    else ``offset · sgn(error)`` (> 0: turn left). Angles in rad."""
    e = wrap_angle(desired - heading)
    if abs(e) <= band:
        return 0.0
    return offset if e > 0.0 else -offset


@njit(cache=True)
def proportional_offset(heading, rate, desired, gain, rate_gain, saturation):
    """δ of the proportional law (module docstring) [rad]: ``sat(gain · wrap(desired − heading) −
    rate_gain · rate)`` limited to ±``saturation`` (> 0: turn left). ``rate``: the turn rate ψ̇
    [rad/s], positive = turning left."""
    d = gain * wrap_angle(desired - heading) - rate_gain * rate
    return min(max(d, -saturation), saturation)


@njit(cache=True)
def heading_rate(heading, filter_state, inv_tau):
    """The filtered derivative ψ̇_f = (ψ − x)/τ of DER_τ [rad/s] (module docstring), written as the
    C++ ``LinearSystem`` output ``(−1/τ) x + (1/τ) ψ`` of the vestibular DER (same operations in both
    controllers)."""
    return (-inv_tau) * filter_state + inv_tau * heading


@njit(cache=True)
def apply_heading_offset(tgt, delta, left_stance, sign):
    """The planner target ``tgt`` (24) with the swing leg's hip-roll angle moved by the lateral
    offset ``sign · delta`` (right swing leg "+", left swing leg "−"); a copy. ``sign`` is
    :data:`LEFT_TURN_LATERAL`, passed as an argument: numba's cache of a kernel that calls this one
    would keep a module constant of the day it was compiled."""
    out = tgt.copy()
    if delta != 0.0:
        lat = sign * delta
        if left_stance:  # right leg swings
            out[N_JOINTS_LEG + _HIP_ROLL] += lat
        else:
            out[_HIP_ROLL] -= lat
    return out


class HeadingControl(LeafSystem):
    r"""Direction control on the balance module's target (module docstring; paper Fig. 8).

    Inputs: ``target`` (24, :class:`walker.supraspinal.balance.BalanceControl`'s), ``world_sensors``
    (12, filtered, §2.10: the heading is slot ``euler_y``, the yaw rate ``w_T_y``), ``left_stance``
    (1, > 0.5 = left leg in stance). Output ``target`` (24): the input with
    :func:`apply_heading_offset` of δ; ``offset`` (1): δ [rad]. Direct feedthrough from every input.
    The band law is stateless; the proportional law with ``rate_tau`` > 0 holds the DER_τ filter
    state (one number, periodic update every ``period``).

    Args:
        offset: Δ [rad], ≥ 0: the band law's offset, the proportional law's saturation (0 = the
            block passes the target through).
        band: half-width b of the band around the desired heading [rad], ≥ 0 (band law only).
        desired: desired heading ψ_d [rad] (positive = left of the start heading).
        law: ``"band"`` (the paper's, as built) or ``"proportional"``.
        gain: K_ψ [rad/rad], ≥ 0 (proportional law).
        rate_gain: K_ψ̇ [s], ≥ 0 (proportional law).
        rate_tau: τ [s] of the turn-rate filter DER_τ, ≥ 0; 0 = the sensed ``w_T_y`` (proportional law).
        period: update period of the filter [s] (the walking period).
        heading0: the filter's initial state [rad]; None = :func:`initial_heading` (ψ̇_f(0) = 0).
    """

    def __init__(self, offset: float, band: float, desired: float = 0.0, *, law: str = "band", gain: float = 0.0,
                 rate_gain: float = 0.0, rate_tau: float = 0.0, period: float = 1e-3, heading0: float | None = None):
        super().__init__()
        if not offset >= 0.0 or not band >= 0.0:
            raise ValueError(f"HeadingControl: offset = {offset} and band = {band} must be >= 0")
        if law not in LAWS:
            raise ValueError(f"HeadingControl: law = {law!r}, allowed {LAWS}")
        if not gain >= 0.0 or not rate_gain >= 0.0 or not rate_tau >= 0.0:
            raise ValueError(f"HeadingControl: gain = {gain}, rate_gain = {rate_gain} and rate_tau = {rate_tau} must be >= 0")
        self.offset, self.band, self.desired = float(offset), float(band), float(desired)
        self.law, self.gain, self.rate_gain, self.rate_tau = law, float(gain), float(rate_gain), float(rate_tau)
        self.period = float(period)
        self.heading0 = initial_heading() if heading0 is None else float(heading0)
        #: DER_τ coefficients: x' = a x + (1 − a) ψ, ψ̇_f = (ψ − x)/τ (unused with τ = 0 or the band law)
        self.filter_a = lowpass_coefficient(self.rate_tau, self.period)
        self.inv_tau = 1.0 / self.rate_tau if self.rate_tau > 0.0 else 0.0
        self.target_in_port = self.DeclareVectorInputPort("target", 3 * N_JOINTS)
        self.world_sensors_port = self.DeclareVectorInputPort("world_sensors", N_WORLD)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self._filtered = self.law == "proportional" and self.rate_tau > 0.0
        if self._filtered:
            self._xd = self.DeclareDiscreteState([self.heading0])
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.target_port = self.DeclareVectorOutputPort("target", 3 * N_JOINTS, self._CalcTarget)
        self.offset_port = self.DeclareVectorOutputPort("offset", 1, self._CalcOffset)
        self.rate_port = self.DeclareVectorOutputPort("turn_rate", 1, self._CalcRate)

    def _rate(self, context, ws) -> float:
        if self._filtered:
            return heading_rate(ws[HEADING_SLOT], context.get_discrete_state(0).get_value()[0], self.inv_tau)
        return ws[YAW_RATE_SLOT]

    def _delta(self, context) -> float:
        ws = self.world_sensors_port.Eval(context)
        psi = ws[HEADING_SLOT]
        if self.law == "proportional":
            return proportional_offset(psi, self._rate(context, ws), self.desired, self.gain, self.rate_gain, self.offset)
        return heading_offset(psi, self.desired, self.offset, self.band)

    def _DoUpdate(self, context, discrete_state):
        x = context.get_discrete_state(0).get_value()[0]
        psi = self.world_sensors_port.Eval(context)[HEADING_SLOT]
        discrete_state.get_mutable_vector(0).SetAtIndex(0, self.filter_a * x + (1.0 - self.filter_a) * psi)

    def _CalcOffset(self, context, output):
        output.SetAtIndex(0, self._delta(context))

    def _CalcRate(self, context, output):
        output.SetAtIndex(0, self._rate(context, self.world_sensors_port.Eval(context)))

    def _CalcTarget(self, context, output):
        left = self.left_stance_port.Eval(context)[0] > 0.5
        output.SetFromVector(apply_heading_offset(np.asarray(self.target_in_port.Eval(context), float),
                                                  self._delta(context), left, LEFT_TURN_LATERAL))
