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
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG
from ..sensors.layout import N_WORLD, WORLD_SENSOR_NAMES

#: slot of the trunk heading ψ in the world sensors (intrinsic X-Y-Z Euler angle about the vertical)
HEADING_SLOT = WORLD_SENSOR_NAMES.index("euler_y")
#: sign of the lateral (rightward, pre-leg-sign) hip-roll offset that turns the walker LEFT
LEFT_TURN_LATERAL = -1.0
#: slot of the hip roll in a leg's joints (walker.model.params.JOINTS)
_HIP_ROLL = 1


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
    (12, filtered, §2.10: the heading is slot ``euler_y``), ``left_stance`` (1, > 0.5 = left leg in
    stance). Output ``target`` (24): the input with :func:`apply_heading_offset` of
    :func:`heading_offset`. Stateless, direct feedthrough from every input.

    Args:
        offset: Δ [rad], ≥ 0 (0 = the block passes the target through).
        band: half-width b of the band around the desired heading [rad], ≥ 0.
        desired: desired heading ψ_d [rad] (positive = left of the start heading).
    """

    def __init__(self, offset: float, band: float, desired: float = 0.0):
        super().__init__()
        if not offset >= 0.0 or not band >= 0.0:
            raise ValueError(f"HeadingControl: offset = {offset} and band = {band} must be >= 0")
        self.offset, self.band, self.desired = float(offset), float(band), float(desired)
        self.target_in_port = self.DeclareVectorInputPort("target", 3 * N_JOINTS)
        self.world_sensors_port = self.DeclareVectorInputPort("world_sensors", N_WORLD)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.target_port = self.DeclareVectorOutputPort("target", 3 * N_JOINTS, self._CalcTarget)
        self.offset_port = self.DeclareVectorOutputPort("offset", 1, self._CalcOffset)

    def _delta(self, context) -> float:
        psi = self.world_sensors_port.Eval(context)[HEADING_SLOT]
        return heading_offset(psi, self.desired, self.offset, self.band)

    def _CalcOffset(self, context, output):
        output.SetAtIndex(0, self._delta(context))

    def _CalcTarget(self, context, output):
        left = self.left_stance_port.Eval(context)[0] > 0.5
        output.SetFromVector(apply_heading_offset(np.asarray(self.target_in_port.Eval(context), float),
                                                  self._delta(context), left, LEFT_TURN_LATERAL))
