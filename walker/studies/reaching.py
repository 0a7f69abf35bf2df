"""Voluntary swing-leg movements with a fixed trunk (paper "Swing leg movement", Figs. 3–5).

Three studies, each a sequence of point-to-point movements executed by the full
swing-leg controller (planner → internal model → stretch reflex → muscles):

* ``center-out`` — 12 ankle targets covering the workspace, 0.5 s out and 0.5 s back
  to the centre (the walking initial posture of the left leg). Targets are the ankle
  positions (and end ankle angles) that the authors' own fixed-trunk run
  ``out_muscle_b`` reached, rounded to 1 mm / 0.01 rad, turned into joint targets by
  closed-form inverse kinematics (:func:`walker.body.kinematics.leg_ik`).
* ``sinusoid`` — all four joints move back and forth between two postures of a stepping
  movement (those of the authors' run ``out1_muscle``) at 1 Hz for 10 s.
* ``random`` — 11 movement times 0.1…1.0 s, 100 random targets each, uniform per joint,
  excluding postures in which any MTU would be shorter than its tendon slack length.
  By default the intervals are those the authors' own random runs cover (a walking-sized
  range); ``random.range_source: soft_limits`` samples 15–85 % of the §2.5 range of
  motion instead, which is how the paper words it.

The "planned" trajectory of a movement is the nominal minimum-jerk quintic from the
previous target (at rest) to the new one in the movement time; errors are the
nRMSE of :mod:`walker.studies.analysis` (RMSE ÷ range of motion).
"""

import json
import math
import multiprocessing as mp
import sys
import time as _time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from ..body.kinematics import ankle_positions, leg_ik
from ..diagrams import build_fixed_trunk
from ..model.params import (DATA_DIR, JOINT_NAMES, JOINTS, MUSCLE_NAMES, N_JOINTS, N_JOINTS_LEG, N_MUSCLES_LEG,
                            initial_joint_angles, joint_limits, muscle_constants)
from ..model.scenario import ScenarioError, dump_scenario, field
from ..muscles.mtu import mtu_lengths
from ..supraspinal import minjerk
from ..supraspinal.schedule import MovementSchedule
from . import analysis, plots
from .animation import write_replay
from .fixed_settings import MODELS, TARGET_SOURCES, authors_targets, effective_setting, parse_exclude
from .reporting import advance_monitored, jsonable, progress_printer

STUDIES = ("center-out", "sinusoid", "random")

#: paper values (Ramadan et al. 2022, "Swing leg movement")
PAPER = {
    "center-out": {"end_deviation_max_m": 0.12e-3, "ankle_path_nrmse": 0.028,
                   "path_length_vs_ankle_rmse": {"R": 0.33, "p": 0.11},
                   "path_length_vs_joint_rmse": {"hip_pitch": {"R": 0.71, "p": 0.01}, "hip_roll": {"R": -0.16, "p": 0.45},
                                                 "knee": {"R": 0.36, "p": 0.08}, "ankle": {"R": 0.25, "p": 0.18}}},
    "sinusoid": {"nrmse": {"hip_pitch": 0.022, "hip_roll": 0.018, "knee": 0.029, "ankle": 0.09}},
    "random": {"description": "Fig. 5: error high below 0.3 s, minimum near 0.4 s; in the walking range below 0.1 "
                              "(hip, knee) and 0.2 (ankle)",
               "walking_range_max_nrmse": {"hip_pitch": 0.1, "hip_roll": 0.1, "knee": 0.1, "ankle": 0.2},
               "minimum_near_s": 0.4,
               "path_length_vs_ankle_rmse": {"R": 0.05, "p": 0.07}},
}

# Ankle targets (trunk frame, m) and end ankle angles (rad) of the 12 centre-out
# movements: the end points of the authors' run out_muscle_b (t = 0.5, 1.5, …, 11.5 s).
CENTER_OUT_TARGETS = [
    [0.701, -0.935, -0.208], [0.706, -0.939, -0.100], [0.701, -0.935, 0.008],
    [-0.170, -1.066, -0.206], [-0.166, -1.075, -0.100], [-0.168, -1.071, -0.030],
    [0.238, -1.172, -0.279], [0.272, -1.171, 0.083], [0.017, -1.215, 0.083],
    [0.520, -1.047, 0.086], [0.520, -1.047, -0.286], [0.017, -1.215, -0.283],
]
CENTER_OUT_ANKLE = [1.44, 1.44, 1.44, 2.08, 2.09, 2.10, 1.45, 1.45, 1.45, 1.75, 1.45, 1.45]
# the two postures of the sinusoid study (authors' run out1_muscle): [hip pitch, hip roll, knee, ankle]
SINUSOID_A = [2.2357, -0.1174, 3.0791, 2.0450]
SINUSOID_B = [2.7365, 0.1174, 1.8830, 1.4415]


@dataclass
class CenterOut:
    movement_time_s: float = field(0.5, range=(0.1, 5.0), doc="duration of every out and return movement")
    targets_m: list[list[float]] = field(CENTER_OUT_TARGETS, doc="ankle targets, trunk frame [m]")
    ankle_rad: list[float] = field(CENTER_OUT_ANKLE, doc="ankle joint angle at each target [rad]")


@dataclass
class Sinusoid:
    frequency_hz: float = field(1.0, range=(0.1, 5.0), doc="back-and-forth frequency")
    duration_s: float = field(10.0, range=(0.5, 600.0))
    posture_a: list[float] = field(SINUSOID_A, doc="[hip pitch, hip roll, knee, ankle] rad")
    posture_b: list[float] = field(SINUSOID_B)


#: Joint intervals [rad] that the authors' own random-target runs (out_rnd_m25…m60) cover:
#: hip pitch, hip roll, knee, ankle (min and max of Llegq over those runs). The paper says
#: "15 to 85 % of the joint range of motion", which these are for a walking-sized range
#: (hip 132–181°, roll ±8°, knee 108–189°, ankle 79–123°), not for the soft limits of §2.5.
AUTHORS_RANDOM_LOW = [2.44, -0.099, 2.10, 1.50]
AUTHORS_RANDOM_HIGH = [3.035, 0.099, 3.09, 2.03]


@dataclass
class RandomTargets:
    movement_times_s: list[float] = field([0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0],
                                          doc="movement times (11, from 0.1 to 1.0 s; 0.25 as in the authors' runs)")
    movements_per_time: int = field(100, range=(1, 10000))
    range_source: str = field("authors_runs", choices=("authors_runs", "soft_limits"),
                              doc="authors_runs: the intervals of the authors' random runs; soft_limits: "
                                  "range_fraction_low..high of the §2.5 joint range of motion")
    range_fraction_low: float = field(0.15, range=(0.0, 0.5))
    range_fraction_high: float = field(0.85, range=(0.5, 1.0))
    seed: int = field(0, range=(0, 2**31 - 1))


@dataclass
class ReachScenario:
    """Scenario of a fixed-trunk reaching study (every field has a bound)."""

    study: str = field("center-out", choices=STUDIES)
    model: str = field("as_built", choices=MODELS,
                       doc="named fixed-trunk setting (walker.studies.fixed_settings): as_built = the walking "
                           "controller with the trunk welded; authors_fixed = fits the authors' recorded fixed-trunk runs; "
                           "improved = beyond them")
    leg: str = field("left", choices=("left", "right"), doc="the moving leg")
    period_s: float = field(1e-3, range=(1e-4, 2e-3), doc="plant step = period of every block")
    muscle_substeps: int = field(0, range=(0, 100), doc="contractile-element substeps per period; 0 = MuscleBank default")
    force_distribution: str = field("as_built", choices=("as_built", "paper", "nnls", "min_stimulation"),
                                    doc="as_built / paper: 6 / 7 pseudo-inverse applications (force_distribution_iterations "
                                        "overrides); nnls; min_stimulation: capacity-weighted (walker.supraspinal.weighted_distribution)")
    force_distribution_iterations: int = field(0, range=(0, 1000),
                                               doc="pseudo-inverse applications; 0 = the model's (as built 6, paper 7, "
                                                   "authors_fixed 15)")
    distribution_exclude: str = field("model", doc="muscles left out of the force distribution: 'model' (the "
                                                   "setting's), 'none', or names such as 'GAS' or 'GAS,SOL'")
    reflex_udot_start: str = field("model", choices=("model", "zero", "u0"),
                                   doc="stretch-reflex u̇ filter at t = 0: zero state (as built, start-up spike) or u(0)")
    internal_model_limits: str = field("model", choices=("model", "ignored", "predicted"),
                                       doc="ignored (as built): the inverse dynamics asks the muscles for the whole "
                                           "torque; predicted: minus the soft-limit torques at the state estimate")
    muscle_start: str = field("model", choices=("model", "slack", "equilibrium"),
                              doc="muscles at t = 0: slack tendons, A = 0.01 (as built) or holding the posture at rest")
    torque_lead_s: float = field(-1.0, range=(-1.0, 0.1),
                                 doc="phase lead T on the inverse-dynamics torques, τ̃ + T·dτ̃/dt [s]; 0 = none (as built); "
                                     "-1 = the model's")
    planner_integration: str = field("model", choices=("model", "explicit", "implicit"),
                                     doc="desired acceleration held over a period: explicit = the planner's state, planned "
                                         "from the state one period earlier (as built); implicit = the integrator after this "
                                         "period's update, planned from the current state (the authors' continuous model)")
    reflex_hold: str = field("model", choices=("model", "zoh", "foh"),
                             doc="discretisation of the stretch reflex's four 2.5-ms filters: zoh = input held over the "
                                 "period (as built), foh = input linear between samples (follows the continuous filter)")
    state_estimate_hold: str = field("model", choices=("model", "zoh", "foh"),
                                     doc="discretisation of the state estimate's LPF: zoh (as built) or foh")
    torque_hold: str = field("model", choices=("model", "start", "midpoint"),
                             doc="muscle force the plant holds over a period: start = F(t_k) (as built), midpoint = "
                                 "F(t_k) + h/2·dF/dt, the continuous force's mean over the period to first order")
    activation_hold: str = field("model", choices=("model", "start", "midpoint"),
                                 doc="stimulation the muscles hold over a period: start = S(t_k) (as built), midpoint = "
                                     "extrapolated to t_k + h/2 (the first-order hold of the activation ODE)")
    torque_lead_joints: str = field("all", choices=("all", "hip"), doc="joints the torque lead applies to")
    targets: str = field("model", choices=("model",) + TARGET_SOURCES,
                         doc="as_built (IK of ankle points, end postures, sampled) or authors_recorded (joint-space "
                             "targets recovered from the authors' runs)")
    state_estimate_tau_s: float = field(0.01, range=(0.0, 0.1), doc="LPF time constant of the internal model's state estimate (as built 0.01)")
    trunk_height_m: float = field(1.5, range=(1.05, 3.0), doc="height of the welded trunk COM")
    hold_other_leg: bool = field(True, doc="plan the other leg to hold its initial posture")
    settle_s: float = field(0.0, range=(0.0, 5.0), doc="hold the initial posture this long before the first movement")
    workers: int = field(1, range=(1, 64), doc="processes for the random study")
    center_out: CenterOut = field(CenterOut())
    sinusoid: Sinusoid = field(Sinusoid())
    random: RandomTargets = field(RandomTargets())

    def check(self):
        try:
            parse_exclude(self.distribution_exclude)
        except ValueError as e:
            raise ScenarioError(f"distribution_exclude = {self.distribution_exclude!r}: {e}") from None
        if self.force_distribution_iterations and self.force_distribution == "nnls":
            raise ScenarioError("force_distribution_iterations applies to the pseudo-inverse methods, not to "
                                "force_distribution = nnls")
        n = len(self.center_out.targets_m)
        if len(self.center_out.ankle_rad) != n:
            raise ValueError(f"center_out.ankle_rad has {len(self.center_out.ankle_rad)} entries, center_out.targets_m has {n}")
        for i, t in enumerate(self.center_out.targets_m):
            if len(t) != 3:
                raise ValueError(f"center_out.targets_m[{i}] must have 3 coordinates, got {len(t)}")
        for name in ("posture_a", "posture_b"):
            if len(getattr(self.sinusoid, name)) != N_JOINTS_LEG:
                raise ValueError(f"sinusoid.{name} must have 4 joint angles")
        for i, T in enumerate(self.random.movement_times_s):
            if not 0.05 <= T <= 5.0:
                raise ValueError(f"random.movement_times_s[{i}] = {T} is out of range: allowed [0.05, 5.0]")


@dataclass
class Movements:
    """A movement sequence of one leg: start posture, then (target, duration) pairs."""

    q_start: np.ndarray  # (8,)
    targets: np.ndarray  # (n, 4) joint targets of the moving leg
    durations: np.ndarray  # (n,)
    settle: float = 0.0

    @property
    def starts(self) -> np.ndarray:
        return self.settle + np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])

    @property
    def end_time(self) -> float:
        return float(self.settle + self.durations.sum())


def _leg_slice(leg: str) -> slice:
    i = 0 if leg == "left" else N_JOINTS_LEG
    return slice(i, i + N_JOINTS_LEG)


def make_schedule(mv: Movements, leg: str, hold_other_leg: bool) -> MovementSchedule:
    sl = _leg_slice(leg)
    n = len(mv.durations) + (1 if mv.settle > 0 else 0)
    targets = np.tile(mv.q_start, (n, 1))
    durations = list(mv.durations)
    starts = list(mv.starts)
    rows = mv.targets
    if mv.settle > 0:
        durations = [mv.settle] + durations
        starts = [0.0] + starts
        rows = np.vstack([mv.q_start[sl], rows])
    targets[:, sl] = rows
    mask = np.zeros(N_JOINTS)
    mask[:] = 1.0 if hold_other_leg else 0.0
    mask[sl] = 1.0
    return MovementSchedule(starts, durations, targets, mask)


def planned_trajectory(mv: Movements, t: np.ndarray, leg: str) -> np.ndarray:
    """Nominal minimum-jerk joint trajectory of the moving leg at times ``t``: (len(t), 4)."""
    sl = _leg_slice(leg)
    out = np.tile(mv.q_start[sl], (len(t), 1))
    prev = mv.q_start[sl]
    for t0, T, tgt in zip(mv.starts, mv.durations, mv.targets):
        m = (t >= t0 - 1e-9) & (t < t0 + T - 1e-9) if T else np.zeros_like(t, bool)
        x, _, _ = minjerk.trajectory(prev, tgt, T, t[m] - t0)
        out[m] = x
        out[t >= t0 + T - 1e-9] = tgt
        prev = tgt
    return out


def center_out_movements(scn: ReachScenario) -> Movements:
    q0 = initial_joint_angles()
    sl = _leg_slice(scn.leg)
    center = q0[sl]
    T = scn.center_out.movement_time_s
    if effective_setting(scn).targets == "authors_recorded":
        rows = authors_targets()["center_out"]
        return Movements(q0, rows.copy(), np.full(len(rows), T), scn.settle_s)
    rows = []
    for p, qa in zip(scn.center_out.targets_m, scn.center_out.ankle_rad):
        p = np.array(p, float)
        if scn.leg == "right":
            p[2] = -p[2]
        rows += [np.concatenate([leg_ik(p, scn.leg), [qa]]), center]
    return Movements(q0, np.array(rows), np.full(len(rows), T), scn.settle_s)


def sinusoid_movements(scn: ReachScenario) -> Movements:
    s = scn.sinusoid
    T = 0.5 / s.frequency_hz
    n = max(int(round(s.duration_s / T)), 1)
    a, b = s.posture_a, s.posture_b
    if effective_setting(scn).targets == "authors_recorded":
        a, b = authors_targets()["sinusoid_a"], authors_targets()["sinusoid_b"]
    rows = [np.array(b if k % 2 == 0 else a, float) for k in range(n)]
    return Movements(initial_joint_angles(), np.array(rows), np.full(n, T), scn.settle_s)


def feasible(q4: np.ndarray, leg: str) -> bool:
    """No MTU of the moving leg shorter than its tendon slack length (paper: such postures excluded)."""
    q8 = initial_joint_angles()
    q8[_leg_slice(leg)] = q4
    mc = muscle_constants()
    return bool(np.all(np.asarray(mtu_lengths(q8)) >= mc.l_slack))


def random_target_bounds(scn: ReachScenario):
    """Per-joint sampling interval (low, high) of the moving leg's random targets [rad]."""
    if scn.random.range_source == "authors_runs":
        return np.array(AUTHORS_RANDOM_LOW), np.array(AUTHORS_RANDOM_HIGH)
    jl = joint_limits()
    sl = _leg_slice(scn.leg)
    lo = jl.q_min[sl] + scn.random.range_fraction_low * jl.range_of_motion[sl]
    hi = jl.q_min[sl] + scn.random.range_fraction_high * jl.range_of_motion[sl]
    return lo, hi


def random_targets(scn: ReachScenario, n: int, rng: np.random.Generator) -> np.ndarray:
    lo, hi = random_target_bounds(scn)
    out = []
    while len(out) < n:
        q = rng.uniform(lo, hi)
        if feasible(q, scn.leg):
            out.append(q)
    return np.array(out)


def random_movements(scn: ReachScenario, movement_time: float, index: int) -> Movements:
    if effective_setting(scn).targets == "authors_recorded":  # the authors' one sequence, for every movement time
        rec = authors_targets()["random"]
        tg = rec[np.arange(scn.random.movements_per_time) % len(rec)]
    else:
        rng = np.random.default_rng([scn.random.seed, index])
        tg = random_targets(scn, scn.random.movements_per_time, rng)
    return Movements(initial_joint_angles(), tg, np.full(len(tg), movement_time), scn.settle_s)


def simulate(scn: ReachScenario, mv: Movements, progress=None, chunk: float = 0.25) -> dict:
    """Run one movement sequence; returns the logged time series and a status.

    Stops cleanly (status ``diverged`` with a reason) at the step where a joint angle turns
    non-finite or lies more than 0.5 rad outside its soft limits (a simulator monitor), or on a
    Drake divergence error, and still returns what was logged.
    """
    sched = make_schedule(mv, scn.leg, scn.hold_other_leg)
    st = effective_setting(scn)
    fd = build_fixed_trunk(
        sched, period=scn.period_s, trunk_height=scn.trunk_height_m,
        muscle_substeps=scn.muscle_substeps or None, force_distribution=scn.force_distribution,
        state_estimate_tau=st.state_estimate_tau_s, distribution_iterations=st.iterations if st.iterations is not None and
        scn.force_distribution != "nnls" else None, distribution_exclude=st.exclude, limit_aware=st.limit_aware,
        torque_lead=st.torque_lead_s * (np.ones(N_JOINTS) if scn.torque_lead_joints == "all" else
                                        np.array([1.0, 1.0, 0.0, 0.0] * 2)),
        planner_integration=st.planner_integration, reflex_hold=st.reflex_hold, state_estimate_hold=st.state_estimate_hold,
        torque_hold=st.torque_hold, activation_hold=st.activation_hold,
    )
    sim = Simulator(fd.diagram)
    ctx = sim.get_mutable_context()
    fd.initialize(ctx, mv.q_start, udot_start=st.udot_start, muscle_start=st.muscle_start)
    sim.Initialize()
    jl = joint_limits()
    t_end = mv.end_time + 1e-9

    def check(root_context):
        t = root_context.get_time()
        q = fd.plant.GetPositions(fd.plant.GetMyContextFromRoot(root_context))[fd.body.q_joint_index]
        if not np.all(np.isfinite(q)):
            return f"non-finite joint angle at t = {t:.3f} s"
        bad = (q < jl.q_min - 0.5) | (q > jl.q_max + 0.5)
        if bad.any():
            j = int(np.argmax(bad))
            return f"joint {j} = {q[j]:.3f} rad more than 0.5 rad outside its range at t = {t:.3f} s"
        return None

    wall0 = _time.perf_counter()
    reason = advance_monitored(sim, t_end, check, progress, chunk)
    status = "completed" if reason is None else "diverged"
    wall = _time.perf_counter() - wall0
    logs = {name: lg.FindLog(ctx) for name, lg in fd.loggers.items()}
    out = {"t": logs["joint_state"].sample_times().copy()}
    for name, log in logs.items():
        out[name] = log.data().T.copy()
    out["status"], out["reason"], out["wall_s"], out["sim_s"] = status, reason, wall, float(ctx.get_time())
    return out


def movement_windows(mv: Movements, t: np.ndarray):
    """Boolean masks of the samples of each movement [t_k, t_k + T_k]."""
    return [(t >= t0 - 1e-9) & (t <= t0 + T + 1e-9) for t0, T in zip(mv.starts, mv.durations)]


def movement_joint_rmse(mv, t, q_leg, planned) -> np.ndarray:
    """Raw joint RMSE of every movement (n, 4) [rad], for the path-length correlations."""
    return np.array([analysis.rmse(q_leg[m], planned[m]) for m in movement_windows(mv, t)])


def _joint_dict(v):
    return {j: float(x) for j, x in zip(JOINTS, v)}


def center_out_metrics(mv: Movements, t, q_leg, leg: str) -> dict:
    """End deviation, per-movement ankle-path nRMSE (mean over movements), path-length correlations."""
    planned = planned_trajectory(mv, t, leg)
    p_act = ankle_positions(q_leg, leg)
    p_plan = ankle_positions(planned, leg)
    ends, lengths, rmse_cart, nrmse_path = [], [], [], []
    for (t0, T, tgt), m in zip(zip(mv.starts, mv.durations, mv.targets), movement_windows(mv, t)):
        i_end = min(int(np.searchsorted(t, t0 + T - 1e-9)), len(t) - 1)
        ends.append(float(np.linalg.norm(p_act[i_end] - ankle_positions(tgt[None], leg)[0])))
        lengths.append(analysis.path_length(p_plan[m]))
        rmse_cart.append(float(analysis.rmse(np.linalg.norm(p_act[m] - p_plan[m], axis=1), 0.0)))
        nrmse_path.append(analysis.path_nrmse(p_act[m], p_plan[m]))
    joint_rmse = movement_joint_rmse(mv, t, q_leg, planned)
    R, p, corr_j = None, None, None
    if len(lengths) >= 3:  # a correlation needs three movements
        R, p = analysis.pearson(lengths, rmse_cart)
        corr_j = {}
        for k, j in enumerate(JOINTS):
            rj, pj = analysis.pearson(lengths, joint_rmse[:, k])
            corr_j[j] = {"R": rj, "p": pj}
    return {
        "end_deviation_max_m": float(np.max(ends)),
        "end_deviation_m": ends,
        "ankle_path_nrmse": float(np.mean(nrmse_path)),
        "ankle_path_nrmse_per_movement": nrmse_path,
        "ankle_rmse_m": rmse_cart,
        "path_length_m": {"min": float(np.min(lengths)), "max": float(np.max(lengths))},
        "path_lengths_m": lengths,
        "path_length_vs_ankle_rmse": {"R": R, "p": p},
        "path_length_vs_joint_rmse": corr_j,
    }


def sinusoid_metrics(mv: Movements, t, q_leg, leg: str) -> dict:
    """Per-joint nRMSE over the whole trial (paper Fig. 4 numbers)."""
    planned = planned_trajectory(mv, t, leg)
    m = (t >= mv.settle - 1e-9) & (t <= mv.end_time + 1e-9)
    return {"nrmse": _joint_dict(analysis.joint_nrmse(q_leg[m], planned[m]))}


def random_sequence_metrics(mv: Movements, t, q_leg, leg: str) -> dict:
    """Per-joint nRMSE over the sequence (paper Fig. 5) and per-movement raw errors for correlations."""
    planned = planned_trajectory(mv, t, leg)
    m_all = (t >= mv.settle - 1e-9) & (t <= mv.end_time + 1e-9)
    rr = movement_joint_rmse(mv, t, q_leg, planned)
    p_act, p_plan = ankle_positions(q_leg, leg), ankle_positions(planned, leg)
    lengths, cart = [], []
    for m in movement_windows(mv, t):
        lengths.append(analysis.path_length(p_plan[m]))
        cart.append(float(analysis.rmse(np.linalg.norm(p_act[m] - p_plan[m], axis=1), 0.0)))
    return {"nrmse": analysis.joint_nrmse(q_leg[m_all], planned[m_all]), "rmse_per_movement": rr,
            "path_lengths": np.array(lengths), "ankle_rmse": np.array(cart)}


# ---------------------------------------------------------------- authors' runs
def authors_runs() -> dict:
    """The authors' fixed-trunk outputs shipped in ``walker/model/data/authors_fixed_trunk.npz``.

    An extract of ``shared/reference/flexiblewalker_fixed_trunk_outputs.npz`` (MODEL_SPEC
    §7.1): runs out_muscle_b (centre-out), out1_muscle (sinusoid), out_rnd_m25…m60
    (random, movement time 0.25…0.60 s), signals tout, Llegq, AnklePosL, DesiredAccelerations.
    """
    d = np.load(DATA_DIR / "authors_fixed_trunk.npz")
    runs = {}
    for k in d.files:
        r, s = k.split("__")
        runs.setdefault(r, {})[s] = d[k]
    return runs


def authors_movements(t: np.ndarray, q_leg: np.ndarray, T: float) -> Movements:
    """Movements of an authors' run, with targets inferred as the posture at each movement's end."""
    n = int(math.floor(t[-1] / T + 1e-6))
    ends = [q_leg[min(int(np.searchsorted(t, (k + 1) * T - 1e-9)), len(t) - 1)] for k in range(n)]
    q0 = np.concatenate([q_leg[0], initial_joint_angles()[N_JOINTS_LEG:]])
    return Movements(q0, np.array(ends), np.full(n, T))


def _uniform(r, step=1e-3):
    """Resample an authors' run (variable-step ode15s output) at a uniform step."""
    t = r["tout"][:, 0]
    tu = np.arange(0.0, t[-1] + 1e-12, step)
    return tu, np.column_stack([np.interp(tu, t, r["Llegq"][:, k]) for k in range(N_JOINTS_LEG)])


def authors_metrics(study: str) -> dict:
    """The same metrics computed on the authors' own fixed-trunk model outputs.

    Their runs are resampled at 1 ms; the targets are inferred as the posture at the end of
    each movement (so an end deviation cannot be computed for them). ``*_recorded_targets``:
    the same metric against the targets their planner was given (recovered from their jerk,
    :mod:`walker.studies.authors_replay`), as our runs with ``targets: authors_recorded`` are measured.
    """
    rec = authors_targets()
    runs = {k: dict(zip(("tout", "Llegq"), _uniform(v))) for k, v in authors_runs().items()}
    for v in runs.values():
        v["tout"] = v["tout"][:, None]
    if study == "center-out":
        r = runs["out_muscle_b"]
        t, q = r["tout"][:, 0], r["Llegq"]
        mv = authors_movements(t, q, 0.5)
        m = center_out_metrics(mv, t, q, "left")
        mr = center_out_metrics(Movements(mv.q_start, rec["center_out"], mv.durations), t, q, "left")
        return {"run": "out_muscle_b", "targets": "inferred: posture at the end of each movement",
                **{k: m[k] for k in ("ankle_path_nrmse", "path_length_m", "path_length_vs_ankle_rmse", "path_length_vs_joint_rmse")},
                "ankle_path_nrmse_recorded_targets": mr["ankle_path_nrmse"],
                "end_deviation_max_m_recorded_targets": mr["end_deviation_max_m"]}
    if study == "sinusoid":
        r = runs["out1_muscle"]
        t, q = r["tout"][:, 0], r["Llegq"]
        mv = authors_movements(t, q, 0.5)
        rows = np.array([rec["sinusoid_b"] if k % 2 == 0 else rec["sinusoid_a"] for k in range(len(mv.durations))])
        mr = sinusoid_metrics(Movements(mv.q_start, rows, mv.durations), t, q, "left")
        return {"run": "out1_muscle", "targets": "inferred: posture at the end of each movement", **sinusoid_metrics(mv, t, q, "left"),
                "nrmse_recorded_targets": mr["nrmse"]}
    out = {"run": "out_rnd_m25..m60", "targets": "inferred: posture at the end of each movement", "movement_time_s": [],
           "nrmse": {j: [] for j in JOINTS}, "nrmse_recorded_targets": {j: [] for j in JOINTS}}
    for name, T in (("out_rnd_m25", 0.25), ("out_rnd_m30", 0.3), ("out_rnd_m40", 0.4), ("out_rnd_m50", 0.5), ("out_rnd_m60", 0.6)):
        r = runs[name]
        t, q = r["tout"][:, 0], r["Llegq"]
        mv = authors_movements(t, q, T)
        m = random_sequence_metrics(mv, t, q, "left")
        n = len(mv.durations)
        mr = random_sequence_metrics(Movements(mv.q_start, rec["random"][np.arange(n) % len(rec["random"])], mv.durations),
                                     t, q, "left")
        out["movement_time_s"].append(T)
        for k, j in enumerate(JOINTS):
            out["nrmse"][j].append(float(m["nrmse"][k]))
            out["nrmse_recorded_targets"][j].append(float(mr["nrmse"][k]))
    return out


# ---------------------------------------------------------------- running a study
def _random_job(args):
    scn, T, index = args
    mv = random_movements(scn, T, index)
    res = simulate(scn, mv)
    sl = _leg_slice(scn.leg)
    q_leg = res["joint_state"][:, sl]
    n_done = int(np.sum(mv.starts + mv.durations <= res["sim_s"] + 1e-9))
    mv_done = Movements(mv.q_start, mv.targets[:n_done], mv.durations[:n_done], mv.settle)
    m = random_sequence_metrics(mv_done, res["t"], q_leg, scn.leg) if n_done else None
    return {"T": T, "index": index, "status": res["status"], "reason": res["reason"], "wall_s": res["wall_s"],
            "sim_s": res["sim_s"], "metrics": m, "t": res["t"], "q_leg": q_leg,
            "planned": planned_trajectory(mv_done, res["t"], scn.leg) if n_done else q_leg * np.nan, "targets": mv.targets}


def run_study(scn: ReachScenario, out_dir, *, replay: bool = True, quiet: bool = False) -> dict:
    """Run ``scn.study``, write every output into ``out_dir`` and return the summary dict.

    Files: ``summary.json``, ``timeseries.npz`` and ``.csv``, PNG figures, ``replay.html``
    (Meshcat) and ``scenario.yaml`` (the resolved scenario). A run that diverges still
    writes what it has, with ``status`` and ``reason`` in the summary.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    sl = _leg_slice(scn.leg)
    msl = slice(0, N_MUSCLES_LEG) if scn.leg == "left" else slice(N_MUSCLES_LEG, 2 * N_MUSCLES_LEG)
    summary = {"study": scn.study, "leg": scn.leg, "setting": effective_setting(scn).as_dict(), "paper": PAPER[scn.study]}
    if scn.study in ("center-out", "sinusoid"):
        mv = center_out_movements(scn) if scn.study == "center-out" else sinusoid_movements(scn)
        res = simulate(scn, mv, progress=None if quiet else progress_printer(scn.study))
        t, q = res["t"], res["joint_state"][:, :N_JOINTS]
        q_leg = q[:, sl]
        n_done = int(np.sum(mv.starts + mv.durations <= res["sim_s"] + 1e-9))
        mv_done = Movements(mv.q_start, mv.targets[:n_done], mv.durations[:n_done], mv.settle)
        planned = planned_trajectory(mv, t, scn.leg)
        p_act, p_plan = ankle_positions(q_leg, scn.leg), ankle_positions(planned, scn.leg)
        summary.update(status=res["status"], reason=res["reason"], simulated_s=res["sim_s"], wall_s=res["wall_s"],
                       realtime_factor=res["sim_s"] / max(res["wall_s"], 1e-9), movements_completed=n_done,
                       movements_planned=len(mv.durations))
        if n_done >= 1:
            metrics = (center_out_metrics if scn.study == "center-out" else sinusoid_metrics)(mv_done, t, q_leg, scn.leg)
        else:
            metrics = {}
        summary["metrics"] = metrics
        summary["authors_model"] = authors_metrics(scn.study)
        arrays = {"t": t, "q": q, "qd": res["joint_state"][:, N_JOINTS:], "planned_leg": planned, "ankle": p_act, "ankle_planned": p_plan,
                  **{k: res[k] for k in ("desired_acceleration", "desired_torque", "muscle_torque", "descending_command",
                                          "stimulation", "muscle_force", "activation")}}
        np.savez_compressed(out / "timeseries.npz", **arrays, muscle_names=np.array(MUSCLE_NAMES))
        header = ["t"] + [f"q_{n}" for n in _joint_names()] + [f"planned_{scn.leg}_{j}" for j in JOINTS] + \
                 [f"ankle_{c}" for c in "xyz"] + [f"ankle_planned_{c}" for c in "xyz"]
        np.savetxt(out / "timeseries.csv", np.column_stack([t, q, planned, p_act, p_plan]), delimiter=",",
                   header=",".join(header), comments="", fmt="%.7g")
        title = f"{scn.study}, {scn.leg} leg, trunk fixed"
        if scn.study == "center-out":
            plots.ankle_paths(out / "ankle_paths.png", p_act, p_plan, title=title)
        plots.joint_trajectories(out / "joint_trajectories.png", t, q_leg, planned, title=title)
        plots.muscle_signals(out / "muscles.png", t, res["stimulation"][:, msl], res["muscle_force"][:, msl],
                             [n.split("_", 1)[1] for n in MUSCLE_NAMES[msl]], title=title)
        if replay:
            write_replay(out / "replay.html", t, q, fixed_trunk=True, trunk_position=(0.0, scn.trunk_height_m, 0.0))
    else:
        jobs = [(scn, float(T), i) for i, T in enumerate(scn.random.movement_times_s)]
        results = []
        t0 = _time.perf_counter()
        if scn.workers > 1:
            with ProcessPoolExecutor(max_workers=scn.workers, mp_context=mp.get_context("spawn")) as ex:
                futs = [ex.submit(_random_job, j) for j in jobs]
                for k, f in enumerate(as_completed(futs)):
                    results.append(f.result())
                    if not quiet:
                        r = results[-1]
                        sys.stderr.write(f"random: {k + 1}/{len(jobs)} sequences done (T = {r['T']:.2f} s, {r['status']}, "
                                         f"{_time.perf_counter() - t0:.0f} s elapsed)\n")
        else:
            for k, j in enumerate(jobs):
                results.append(_random_job(j))
                if not quiet:
                    r = results[-1]
                    sys.stderr.write(f"random: {k + 1}/{len(jobs)} sequences done (T = {r['T']:.2f} s, {r['status']}, "
                                     f"{_time.perf_counter() - t0:.0f} s elapsed)\n")
        results.sort(key=lambda r: r["index"])
        mts, mean, rows = [], {j: [] for j in JOINTS}, []
        lengths, cart = [], []
        for r in results:
            mts.append(r["T"])
            m = r["metrics"]
            for k, j in enumerate(JOINTS):
                mean[j].append(float(m["nrmse"][k]) if m is not None else float("nan"))
            if m is not None:
                for i in range(len(m["path_lengths"])):
                    rows.append([r["T"], i, *m["rmse_per_movement"][i], m["path_lengths"][i], m["ankle_rmse"][i]])
                lengths += list(m["path_lengths"])
                cart += list(m["ankle_rmse"])
        rows = np.array(rows)
        corr = {}
        if len(rows) > 2:
            R, p = analysis.pearson(lengths, cart)
            corr["path_length_vs_ankle_rmse"] = {"R": R, "p": p}
            corr["path_length_vs_joint_rmse"] = {}
            for k, j in enumerate(JOINTS):
                rj, pj = analysis.pearson(rows[:, -2], rows[:, 2 + k])
                corr["path_length_vs_joint_rmse"][j] = {"R": rj, "p": pj}
        sim_s = sum(r["sim_s"] for r in results)
        wall = _time.perf_counter() - t0
        summary.update(status="completed" if all(r["status"] == "completed" for r in results) else "diverged",
                       reason="; ".join(f"T={r['T']}: {r['reason']}" for r in results if r["reason"]) or None,
                       simulated_s=sim_s, wall_s=wall, workers=scn.workers,
                       movements_completed=int(len(rows)), movements_planned=int(sum(len(r["targets"]) for r in results)))
        summary["metrics"] = {"movement_time_s": mts, "nrmse": mean, **corr}
        summary["authors_model"] = authors_metrics("random")
        header = "movement_time_s,index," + ",".join(f"rmse_{j}_rad" for j in JOINTS) + ",path_length_m,ankle_rmse_m"
        np.savetxt(out / "movements.csv", rows, delimiter=",", header=header, comments="", fmt="%.7g")
        np.savez_compressed(out / "timeseries.npz", **{f"T{r['T']:.2f}_{k}": r[k] for r in results for k in ("t", "q_leg", "planned", "targets")})
        header = ["sequence_movement_time_s", "t"] + [f"q_{scn.leg}_{j}" for j in JOINTS] + [f"planned_{scn.leg}_{j}" for j in JOINTS]
        np.savetxt(out / "timeseries.csv", np.vstack([np.column_stack([np.full(len(r["t"]), r["T"]), r["t"], r["q_leg"], r["planned"]]) for r in results]),
                   delimiter=",", header=",".join(header), comments="", fmt="%.7g")
        plots.error_vs_movement_time(out / "error_vs_movement_time.png", mts, mean, None, summary["authors_model"],
                                     title=f"random targets, {scn.random.movements_per_time} movements per time")
        pick = min(results, key=lambda r: abs(r["T"] - 0.4))
        w = pick["t"] <= min(pick["t"][-1], 10.0)
        plots.joint_trajectories(out / "joint_trajectories.png", pick["t"], pick["q_leg"], pick["planned"],
                                 title=f"random targets, T = {pick['T']:.2f} s (first 10 s)", t_window=(0, 10.0))
        if replay:
            q8 = np.tile(initial_joint_angles(), (int(w.sum()), 1))
            q8[:, sl] = pick["q_leg"][w]
            write_replay(out / "replay.html", pick["t"][w], q8, fixed_trunk=True, trunk_position=(0.0, scn.trunk_height_m, 0.0))
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    return summary


def _joint_names():
    return JOINT_NAMES
