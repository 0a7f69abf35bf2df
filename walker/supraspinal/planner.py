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


#: allowed re-planning horizon past the plan's end [s] (0 = off, as built)
HORIZON_RANGE = (FREEZE_BELOW, 0.3)


def check_horizon(horizon: float) -> None:
    """A clear error for a re-planning horizon outside 0 (off) or :data:`HORIZON_RANGE`."""
    if horizon != 0.0 and not HORIZON_RANGE[0] <= horizon <= HORIZON_RANGE[1]:
        raise ValueError(f"late-swing re-planning horizon = {horizon} s is out of range: allowed 0 (off) or "
                         f"[{HORIZON_RANGE[0]:g}, {HORIZON_RANGE[1]:g}] s")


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
    As built it is a state output (no direct feedthrough): the command held over
    ``[t_k, t_k + h]`` is ``a_k = a_{k-1} + h j_{k-1}``, whose jerk was planned from the state
    measured one period earlier (forward Euler on ``∫j``) — one period of latency between the
    measured state and the command. ``integration="implicit"`` outputs the integrator after this
    period's update instead, ``a_k = a_{k-1} + h j_k`` with ``j_k`` planned from the state
    measured at ``t_k`` (backward Euler, direct feedthrough of the inputs): the value held over
    the period is then the continuous integral's mean over it to first order, as in the
    authors' continuous-time (ode15s) fixed-trunk model (issue 11); the discrete state and its
    update are the same in both.

    ``horizon`` [s] > 0 (an extension, not in the original): a late swing that outlasts its plan
    (the foot still up) keeps re-planning to the current target with the remaining time held at
    ``horizon`` instead of commanding 0 (:func:`walker.supraspinal.minjerk.receding_update`); the
    block then has a further input ``early`` (1, the state machine's EarlyLate flag, > 0.5 = early
    swing, where the option is off: the state machine ends early swing at the end of its plan, and
    the walk's first phase, planned from t = 0, would otherwise see one receding period); 0 = as built.

    Inputs: ``joint_state`` (16: q, q̇), ``joint_acceleration`` (8: q̈),
    ``target`` (24: angles, velocities, accelerations), ``phase`` (2: id, duration
    T_tot [s]), ``swing_mask`` (8: 1 = joint is planned).
    """

    #: ``integration`` choices: the as-built state output, or the updated integrator (feedthrough)
    INTEGRATIONS = ("explicit", "implicit")

    def __init__(self, period: float = 1e-3, integration: str = "explicit", horizon: float = 0.0):
        super().__init__()
        if integration not in self.INTEGRATIONS:
            raise ValueError(f"planner integration must be one of {', '.join(self.INTEGRATIONS)}, got {integration!r}")
        check_horizon(horizon)
        self.horizon = float(horizon)
        self.period = float(period)
        self.integration = integration
        self.joint_state_port = self.DeclareVectorInputPort("joint_state", 2 * N_JOINTS)
        self.joint_acceleration_port = self.DeclareVectorInputPort("joint_acceleration", N_JOINTS)
        self.target_port = self.DeclareVectorInputPort("target", 3 * N_JOINTS)
        self.phase_port = self.DeclareVectorInputPort("phase", 2)
        self.swing_mask_port = self.DeclareVectorInputPort("swing_mask", N_JOINTS)
        self.early_port = self.DeclareVectorInputPort("early", 1) if self.horizon > 0.0 else None
        init = np.zeros(minjerk.STATE_SIZE)
        init[minjerk.I_PHASE] = -1.0  # forces a reset at the first update
        self._plan_index = self.DeclareDiscreteState(init)
        self._out_index = self.DeclareDiscreteState(N_JOINTS)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        if integration == "explicit":
            self.desired_acceleration_port = self.DeclareStateOutputPort("desired_acceleration", self._out_index)
        else:
            self.desired_acceleration_port = self.DeclareVectorOutputPort("desired_acceleration", N_JOINTS,
                                                                          self._CalcUpdatedAcceleration)

    def _step(self, context):
        phase = self.phase_port.Eval(context)
        return minjerk.planner_step(
            context.get_discrete_state(self._plan_index).get_value(), self.joint_state_port.Eval(context),
            self.joint_acceleration_port.Eval(context), self.target_port.Eval(context), phase[0], phase[1],
            self.period, FREEZE_BELOW, self.swing_mask_port.Eval(context), ACCEL_LIMIT, self._horizon_now(context),
        )

    def _horizon_now(self, context) -> float:
        """The re-planning horizon in force: 0 (as built) in early swing or without the option."""
        if self.early_port is None or self.early_port.Eval(context)[0] > 0.5:
            return 0.0
        return self.horizon

    def _CalcUpdatedAcceleration(self, context, output):
        output.SetFromVector(self._step(context)[1])

    def _DoUpdate(self, context, discrete_state):
        s_next, acc = self._step(context)
        discrete_state.get_mutable_vector(self._plan_index).SetFromVector(s_next)
        discrete_state.get_mutable_vector(self._out_index).SetFromVector(acc)
