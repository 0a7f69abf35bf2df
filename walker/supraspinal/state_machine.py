"""The walking state machine (MODEL_SPEC §6.1): :class:`GaitStateMachine`, the Stateflow chart
of four global states that switches stance and swing and the planner's phases."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG, raw
from ..sensors.layout import N_BODY
from .step_timing import early_swing_ends

_CONTROL = raw()["control"]
_FSM = _CONTROL["fsm"]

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


def check_step_timing(timing_min: float, xcom_band, early_swing_duration: float) -> tuple[float, tuple[float, float]]:
    """``(timing_min, (ξ_lo, ξ_hi))`` checked: 0 (off) or in [0.05 s, the early swing's duration), ξ_lo < ξ_hi."""
    timing_min = float(timing_min)
    lo, hi = (float(x) for x in xcom_band)
    if timing_min != 0.0 and not 0.05 <= timing_min < early_swing_duration:
        raise ValueError(f"step timing minimum early swing = {timing_min} s is out of range: allowed 0 (off) or "
                         f"[0.05, {early_swing_duration:g}) s (below the as-built early swing)")
    if not lo < hi:
        raise ValueError(f"step timing XcoM band ({lo}, {hi}) m: the lower bound must be below the upper")
    return timing_min, (lo, hi)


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
      :class:`walker.supraspinal.planner.MinimumJerkPlanner` convention;
    * ``left_stance`` (1): LeftRight = State0 ∨ State1 (1 ⇔ left leg stance, right swings);
    * ``early`` (1): EarlyLate = State0 ∨ State2 (1 ⇔ early swing);
    * ``swing_mask`` (8): 1 on the four joints of the swing leg;
    * ``state`` (1): the FSM state 0..3;
    * ``trailing_stance`` (1): 1 during the first ``double_support`` seconds after a heel
      strike, while the trailing (new swing) leg keeps its stance reflexes
      (:class:`walker.spinal.leg_selector.LegSelector`); always 0 as built (``double_support = 0``: the
      trailing leg switches to swing control at once, MODEL_SPEC §8 item 12).

    ``timing_min`` [s] > 0 (an extension, :mod:`walker.supraspinal.step_timing`): early swing also
    ends once it has lasted ``timing_min`` and the lateral XcoM is outside ``xcom_band`` (ξ_lo, ξ_hi)
    [m]; then the block has a further input ``body_sensors`` (13, the filtered body sensors of §2.10).
    0 (default) = as built, no such input.
    """

    def __init__(self, period: float = 5e-4, step_duration: float = STEP_DURATION, double_support: float = 0.0,
                 timing_min: float = 0.0, xcom_band: tuple[float, float] = (-0.03, 0.2)):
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
        self.timing_min, self.xcom_band = check_step_timing(timing_min, xcom_band, self.early_swing_duration)
        self.contact_port = self.DeclareVectorInputPort("contact", 2)
        self.body_sensors_port = self.DeclareVectorInputPort("body_sensors", N_BODY) if self.timing_min > 0.0 else None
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
        if self.timing_min > 0.0 and s % 2 == 0 and s_next == s and early_swing_ends(
                t - t_entry, self.early_swing_duration, 0.5 * self.period, self.body_sensors_port.Eval(context), s < 2,
                self.timing_min, *self.xcom_band):
            s_next = s + 1  # the XcoM rule ends early swing sooner (walker.supraspinal.step_timing)
        if s_next != s:
            discrete_state.get_mutable_vector(self._state_index).SetFromVector([float(s_next), t, phase_id + 1.0])
            # a heel strike (late -> early) opens the double-support window of the trailing leg
            trailing = self.double_support > 0.0 and s_next % 2 == 0
            for name, v in self.outputs_of(s_next, phase_id + 1.0, trailing).items():
                discrete_state.get_mutable_vector(self._out_index[name]).SetFromVector(v)
        elif (context.get_discrete_state(self._out_index["trailing_stance"]).GetAtIndex(0) > 0.5
              and t - t_entry >= self.double_support - 0.5 * self.period):
            discrete_state.get_mutable_vector(self._out_index["trailing_stance"]).SetFromVector([0.0])
