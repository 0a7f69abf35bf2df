r"""Obstacle avoidance (paper "Obstacle avoidance", eq. 24, Table 4; MODEL_SPEC §7.1): the early-swing
targets of ONE scheduled step follow a linear map of the obstacle's size, :class:`ObstacleTargetOverride`.

.. math::

    \tilde\theta_i = \alpha_i\, h_o + c_i \qquad (24)

with Table 4's values (rad/m, rad): α_hip = −1.5832, α_knee = −3.6941, α_ankle = 0,
α_hiproll = −1.2; c_hip = 2.3899, c_knee = 2.3085, c_ankle = 1.25, c_hiproll = 0.
``h_o`` [m] is the obstacle extension plus a safety margin: its height for stepping over (the
sagittal joints i = hip pitch, knee, ankle are overridden, hip roll keeps the balance law) or its
width for stepping around (i = hip roll only, the sagittal joints keep the balance law).

Conventions (decided here, checked against MODEL_SPEC §2.3 and §6.3)
-------------------------------------------------------------------
* The targets are **joint angles in the Geyer convention** of the controller (hip pitch 180° =
  straight, < 180° flexion; knee 180° = straight; ankle 90° neutral, > 90° plantarflexion; hip
  roll 0 neutral, + = abduction on both legs). This is the only reading under which Table 4 is
  sensible: c_hip = 2.39 rad (137°) and c_knee = 2.31 rad (132°) are near the as-built early-swing
  targets (θ̃_HP ≈ 2.25 rad, swk), and the negative α's add hip and knee FLEXION with height
  (h_o = 0.30 m: hip 1.91 rad = 110°, knee 1.20 rad = 69°); c_ankle = 1.25 rad = 72° is a
  dorsiflexed foot (as-built 1.4 rad), inside the 70° joint stop.
* The map gives the **absolute** target angle (eq. 24 as printed), not an offset to the balance
  target; for hip roll c = 0, so θ̃_HR = −1.2·h_o.
* Hip roll acts on the **swing leg's joint angle** directly (abduction-positive on both legs),
  not through the mirrored sign that the balance law's roll filter gets (§6.3). With α < 0, a
  positive ``h_o`` is adduction, i.e. a **medial** shift of the swing foot, a negative ``h_o``
  (abduction) a **lateral** one; :func:`eq24_targets` takes the width and the side and signs it.
  With the hip ≈ 0.9–1.0 m above the sole, 1.2 rad/m moves the foot sideways by ≈ 1.1–1.2 h_o
  relative to a neutral hip roll, the paper's Fig. 6B ("shifted sideways by the width plus a margin").
* Only the target **angles** change; the target velocities and accelerations stay as built
  (0 for the hip and knee, the ankle's hard-coded 20 rad/s and 20 rad/s², §6.3).

Which step, which window
------------------------
A **scheduled step count**: step k (k = 0, 1, … counted from t = 0; the walk starts in right
early swing, so even k swing the right leg, odd k the left) has the FSM phase id 2k during its
early swing (every FSM transition increments the id, and the four states cycle). The override
is active while the FSM is in early swing (``early``) with phase id 2k: from the contralateral heel
strike (toe-off of the swing leg) to the early→late switch 0.3 s later, the paper's "mid-swing";
from then on the targets are the balance law's again (its τ = 0.1 s filters keep running on the
sensors during the override, so late swing resumes exactly the as-built law). The study
(:mod:`walker.studies.obstacle`) places the obstacle where the swing foot of step k passes in an
unobstructed reference walk, so the step that crosses the obstacle is the scheduled one.

**Lead and trail leg.** In this gait the swing foot sweeps medially past the stance foot at
mid-swing (ball tracks of the two feet overlap there), so an obstacle in the lead foot's path at
mid-swing is also in the trail foot's path one step later: the override therefore holds up to two
steps, the lead step k and the trail step k + 1 (phase id 2k + 2), as a person lifts both legs
over an obstacle. Step-over: the same eq. (24) targets for both. Step-around: the trail leg's hip
roll is eq. (24) for a side of its own (by default the opposite, so both feet pass on the same side
of the obstacle: lead medial = trail lateral; the study picks the side the trail foot's own path is
on). ``trail=False`` overrides the lead step only (the paper speaks of one step).

The override is a 10-vector, per step ``[phase id, θ̃_HP, θ̃_HR, θ̃_K, θ̃_A]`` (NaN = joint not
overridden, phase id −1 = unused, :data:`OVERRIDE_OFF`), the same constant in the block diagram
(:class:`ObstacleTargetOverride` between :class:`walker.supraspinal.balance.BalanceControl` and
the planner) and in the fused controller (:mod:`walker.fused`), both through
:func:`apply_override`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG

#: Table 4 (paper; MODEL_SPEC §7.1): α [rad/m] per joint in the slot order hip pitch, hip roll, knee, ankle
ALPHA = (-1.5832, -1.2, -3.6941, 0.0)
#: Table 4: c [rad] per joint, same order
C = (2.3899, 0.0, 2.3085, 1.25)
#: which joints each strategy overrides (slot order hip pitch, hip roll, knee, ankle)
STRATEGY_JOINTS = {"over": (True, False, True, True), "around": (False, True, False, False)}
SIDES = ("medial", "lateral")
#: steps an override can hold (lead and trail leg)
OVERRIDE_STEPS = 2
#: the override constant: per step [phase id, θ̃_HP, θ̃_HR, θ̃_K, θ̃_A]
OVERRIDE_SIZE = 5 * OVERRIDE_STEPS
#: the override constant that disables it (phase ids −1)
OVERRIDE_OFF = np.tile([-1.0, np.nan, np.nan, np.nan, np.nan], OVERRIDE_STEPS)


def eq24_targets(strategy: str, h_o: float, side: str = "medial") -> np.ndarray:
    """Eq. (24) for one strategy: the 4 swing-leg target angles [rad] (hip pitch, hip roll, knee,
    ankle; Geyer convention), NaN where the balance law is kept.

    ``strategy`` ``"over"``: h_o = obstacle height + margin [m], hip pitch, knee and ankle;
    ``"around"``: h_o = obstacle width + margin [m], hip roll, signed by ``side`` (medial = +h_o =
    adduction, lateral = −h_o = abduction; module docstring).
    """
    if strategy not in STRATEGY_JOINTS:
        raise ValueError(f"strategy = {strategy!r}: allowed {', '.join(STRATEGY_JOINTS)}")
    if side not in SIDES:
        raise ValueError(f"side = {side!r}: allowed {', '.join(SIDES)}")
    if not 0.0 <= h_o <= 1.0:
        raise ValueError(f"h_o = {h_o} m is out of range: allowed [0, 1] m")
    h = -h_o if (strategy == "around" and side == "lateral") else h_o
    return np.array([ALPHA[j] * h + C[j] if on else np.nan for j, on in enumerate(STRATEGY_JOINTS[strategy])])


def override_vector(step: int, strategy: str, h_o: float, side: str = "medial", trail: bool = True,
                    trail_side: str | None = None) -> np.ndarray:
    """The override constant (:data:`OVERRIDE_SIZE`) for the lead step ``step`` (≥ 0; phase id 2·step) and,
    with ``trail``, the next step (the other leg, phase id 2·step + 2; module docstring).

    The trail leg gets the same sagittal targets; stepping around, its hip roll is eq. (24) for
    ``trail_side`` of ITS leg (default: the opposite of ``side``, so that both feet pass the obstacle
    on the same side of the walker: lead medial = trail lateral).
    """
    if not 0 <= int(step) <= 100000:
        raise ValueError(f"step = {step} is out of range: allowed [0, 100000]")
    ov = OVERRIDE_OFF.copy()
    ov[0], ov[1:5] = 2.0 * int(step), eq24_targets(strategy, h_o, side)
    if trail:
        other = (SIDES[1 - SIDES.index(side)] if trail_side is None else trail_side) if strategy == "around" else side
        ov[5], ov[6:10] = 2.0 * int(step) + 2.0, eq24_targets(strategy, h_o, other)
    return ov


def check_override(override) -> np.ndarray:
    """``override`` as a float 5-vector (None = :data:`OVERRIDE_OFF`), with a clear error for a wrong size."""
    if override is None:
        return OVERRIDE_OFF.copy()
    ov = np.asarray(override, dtype=float).ravel()
    if ov.size != OVERRIDE_SIZE:
        raise ValueError(f"obstacle override: expected {OVERRIDE_SIZE} values ({OVERRIDE_STEPS} x [phase id, hip pitch, "
                         f"hip roll, knee, ankle]), got {ov.size}")
    return ov


@njit(cache=True)
def override_active(phase_id, early, ov):
    """Which step of the override ``ov`` applies now (0, 1), or −1: early swing of a scheduled phase id."""
    if not early:
        return -1
    for j in range(OVERRIDE_STEPS):
        if ov[5 * j] >= 0.0 and abs(phase_id - ov[5 * j]) < 0.5:
            return j
    return -1


@njit(cache=True)
def apply_override(tgt, phase_id, left_stance, early, ov):
    """Replace, in place, the swing leg's target angles of the planner's 24-vector ``tgt``
    (:func:`walker.supraspinal.balance.swing_targets`) by the non-NaN entries of ``ov[1:5]`` while
    :func:`override_active`. Left stance → the right leg (slots 4..7) swings."""
    j = override_active(phase_id, early, ov)
    if j < 0:
        return
    first = N_JOINTS_LEG if left_stance else 0
    for k in range(N_JOINTS_LEG):
        v = ov[5 * j + 1 + k]
        if not math.isnan(v):
            tgt[first + k] = v


class ObstacleTargetOverride(LeafSystem):
    """Eq. (24) target override of one scheduled step's early swing (module docstring), a stateless
    block between :class:`walker.supraspinal.balance.BalanceControl` and the planner.

    Inputs: ``target`` (24, the balance law's), ``phase`` (2: phase id, T_tot), ``left_stance`` (1),
    ``early`` (1) (from :class:`walker.supraspinal.state_machine.GaitStateMachine`). Output ``target``
    (24): the input with the swing leg's angles replaced while active (direct feedthrough).

    Args:
        override: per step ``[phase id, θ̃_HP, θ̃_HR, θ̃_K, θ̃_A]`` (:func:`override_vector`; NaN = keep,
            phase id −1 = unused).
    """

    def __init__(self, override):
        super().__init__()
        self.override = check_override(override)
        self.target_in_port = self.DeclareVectorInputPort("target", 3 * N_JOINTS)
        self.phase_port = self.DeclareVectorInputPort("phase", 2)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.early_port = self.DeclareVectorInputPort("early", 1)
        self.target_port = self.DeclareVectorOutputPort("target", 3 * N_JOINTS, self._CalcTarget)

    def _CalcTarget(self, context, output):
        tgt = np.array(self.target_in_port.Eval(context), dtype=float)
        apply_override(tgt, float(self.phase_port.Eval(context)[0]), self.left_stance_port.Eval(context)[0] > 0.5,
                       self.early_port.Eval(context)[0] > 0.5, self.override)
        output.SetFromVector(tgt)
