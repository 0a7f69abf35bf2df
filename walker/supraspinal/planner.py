"""The supraspinal movement planner (MODEL_SPEC §6.4): :class:`MinimumJerkPlanner`, the
online re-planned quintic of the "Minimal Jerk" block (kernels in :mod:`walker.supraspinal.minjerk`)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, raw
from . import minjerk

_PLANNER = raw()["control"]["planner"]
#: |desired acceleration| saturation [rad/s²] (§6.4)
ACCEL_LIMIT = float(_PLANNER["accel_saturation_rad_s2"])
#: the planner stops re-planning below this remaining time [s] (§6.4, "timelimit")
FREEZE_BELOW = float(_PLANNER["minimum_jerk_freeze_below_s"])


class MinimumJerkPlanner(LeafSystem):
    """Online minimum-jerk planner for the 8 leg joints (MODEL_SPEC §6.4, paper eqs. 3–9).

    At every period ``h`` it re-plans a quintic from the measured, undelayed joint
    state ``(q, q̇, q̈)`` to the target ``(θ̃, θ̃̇, θ̃̈)`` in the remaining phase time
    ``T = T_tot − t_e`` and integrates the plan's initial jerk ``6 a_3`` into the
    desired acceleration (forward Euler, the integral of eq. 9). Below
    ``T = 0.03 s`` the last coefficients are frozen (see :mod:`walker.supraspinal.minjerk`).
    A new phase id resets the integrators and the phase timer.

    Output ``desired_acceleration`` (8, rad/s²) =
    ``clip(∫j, ±2000) · swing_mask · [t_e < T_tot]`` — zero for joints that are not
    planned (the stance leg) and once the phase has expired (as built for late swing).
    It is a state output (no direct feedthrough).

    Inputs: ``joint_state`` (16: q, q̇), ``joint_acceleration`` (8: q̈),
    ``target`` (24: angles, velocities, accelerations), ``phase`` (2: id, duration
    T_tot [s]), ``swing_mask`` (8: 1 = joint is planned).
    """

    def __init__(self, period: float = 1e-3):
        super().__init__()
        self.period = float(period)
        self.joint_state_port = self.DeclareVectorInputPort("joint_state", 2 * N_JOINTS)
        self.joint_acceleration_port = self.DeclareVectorInputPort("joint_acceleration", N_JOINTS)
        self.target_port = self.DeclareVectorInputPort("target", 3 * N_JOINTS)
        self.phase_port = self.DeclareVectorInputPort("phase", 2)
        self.swing_mask_port = self.DeclareVectorInputPort("swing_mask", N_JOINTS)
        init = np.zeros(minjerk.STATE_SIZE)
        init[minjerk.I_PHASE] = -1.0  # forces a reset at the first update
        self._plan_index = self.DeclareDiscreteState(init)
        self._out_index = self.DeclareDiscreteState(N_JOINTS)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.desired_acceleration_port = self.DeclareStateOutputPort("desired_acceleration", self._out_index)

    def _DoUpdate(self, context, discrete_state):
        phase = self.phase_port.Eval(context)
        s_next, acc = minjerk.planner_step(
            context.get_discrete_state(self._plan_index).get_value(), self.joint_state_port.Eval(context),
            self.joint_acceleration_port.Eval(context), self.target_port.Eval(context), phase[0], phase[1],
            self.period, FREEZE_BELOW, self.swing_mask_port.Eval(context), ACCEL_LIMIT,
        )
        discrete_state.get_mutable_vector(self._plan_index).SetFromVector(s_next)
        discrete_state.get_mutable_vector(self._out_index).SetFromVector(acc)
