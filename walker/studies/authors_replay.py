"""Replay of the authors' recorded fixed-trunk runs through our blocks (MODEL_SPEC §7.1).

The authors' fixed-trunk model (``RamadanModel_fixed2.slx``, ode15s) is not available, only its
recorded outputs (``flexiblewalker_fixed_trunk_outputs.npz``: per run ``tout``, ``ConfigSwing``
= [q, q̇, q̈] of the left (swing) leg, ``Rlegq``, ``DesiredAccelerations``, ``MuscleTorque``,
``Jerk``, …). Each function below drives one block, or the open-loop muscle path, with a recorded
run and returns what the block computes beside what the run recorded, so that the first block
that disagrees can be found — and pinned by tests (``tests/test_authors_replay.py``):

* :func:`body_acceleration` — the welded-trunk plant: recorded muscle torques + the soft-limit
  torques (§2.5) at the recorded (q, q̇) → q̈, against the recorded q̈;
* :func:`planner_jerk` — the online minimum-jerk planner (§6.4): the jerk ``6 a₃`` it commands at
  the recorded state for given joint-space targets, against the recorded jerk, and
  :func:`recover_targets`, the inverse (targets from the recorded jerk);
* :func:`muscle_path` — state estimate → inverse dynamics → force distribution → inverse muscle
  model → stretch reflex → muscles, driven open loop by the recorded kinematics and desired
  accelerations; the realised muscle torque ``R F`` against the recorded ``MuscleTorque``.

Agreement is measured as the relative RMS error ``RMS(ours − theirs) / RMS(theirs)`` per joint
(:func:`relative_rms`). The repository ships a short extract of the runs these functions need
(``walker/model/data/authors_fixed_trunk_blocks.npz``, :func:`load_run`); pass ``path`` to read the
full reference file instead.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from ..body.plant import R_WM, add_body, joint_limit_torque, make_controller_plant
from ..diagrams import STATE_ESTIMATE_TAU
from ..model.params import DATA_DIR, N_JOINTS, N_JOINTS_LEG, N_MUSCLES, muscle_constants
from ..muscles.mtu import StimulationMidpoint, _muscle_state_step, geometry_outputs, mtu_lengths, muscle_outputs
from ..sensors.filters import lowpass_coefficient
from ..spinal.stretch_reflex import StretchReflex
from ..supraspinal import minjerk
from ..supraspinal.internal_model import InverseDynamics, distribute_forces, excluded_columns, inverse_muscle

#: the shipped extract (first 2 s of out1_muscle, out_muscle_b, out_rnd_m40, out_rnd_m30): see :func:`write_extract`
EXTRACT = DATA_DIR / "authors_fixed_trunk_blocks.npz"
#: signals kept in the extract
SIGNALS = ("tout", "ConfigSwing", "Rlegq", "DesiredAccelerations", "MuscleTorque", "Jerk")
#: movement time of each recorded run [s] (every run is a sequence of equal-length movements from t = 0)
MOVEMENT_TIME = {"out1_muscle": 0.5, "out2_muscle": 0.5, "out3_muscle": 0.5, "out4_muscle": 0.5, "out_muscle": 0.5,
                 "out_muscle_b": 0.5, "out_multidir": 0.5, "out_random": 0.5, "out_rnd_m25": 0.25, "out_rnd_m30": 0.3,
                 "out_rnd_m40": 0.4, "out_rnd_m50": 0.5, "out_rnd_m60": 0.6}


@dataclass
class RecordedRun:
    """One recorded run of the authors' fixed-trunk model (left leg = swing leg)."""

    name: str
    t: np.ndarray            # (n,) s, variable-step (ode15s)
    q: np.ndarray            # (n, 4) left leg [rad]: hip pitch, hip roll, knee, ankle (Geyer)
    qd: np.ndarray           # (n, 4) [rad/s]
    qdd: np.ndarray          # (n, 4) [rad/s²]
    q_right: np.ndarray      # (n, 4)
    desired_acceleration: np.ndarray  # (n, 8) planner output [rad/s²]
    muscle_torque: np.ndarray         # (n, 8) muscle torques without the soft limits [N·m]
    jerk: np.ndarray                  # (n, 4) left-leg planner jerk [rad/s³] (the knee channel is recorded as 0)
    movement_time: float

    def window(self, t_end: float) -> "RecordedRun":
        m = self.t <= t_end + 1e-12
        return RecordedRun(self.name, *(getattr(self, k)[m] for k in ("t", "q", "qd", "qdd", "q_right",
                                                                      "desired_acceleration", "muscle_torque", "jerk")),
                           self.movement_time)


def load_run(name: str, path=None) -> RecordedRun:
    """A recorded run from the shipped extract (default) or the full reference ``path``."""
    src = Path(path) if path is not None else EXTRACT
    with np.load(src) as d:
        key = f"{name}__tout"
        if key not in d.files:
            runs = sorted({k.split("__")[0] for k in d.files})
            raise KeyError(f"run {name!r} not in {src}; available: {', '.join(runs)}")
        s = {k: np.asarray(d[f"{name}__{k}"], float) for k in SIGNALS}
    cs = s["ConfigSwing"]
    return RecordedRun(name, s["tout"][:, 0], cs[:, :4], cs[:, 4:8], cs[:, 8:12], s["Rlegq"], s["DesiredAccelerations"],
                       s["MuscleTorque"], s["Jerk"], MOVEMENT_TIME.get(name, 0.5))


def write_extract(reference_path, out_path=EXTRACT, runs=("out1_muscle", "out_muscle_b", "out_rnd_m40", "out_rnd_m30"),
                  t_end=2.0) -> Path:
    """Write the shipped extract: the first ``t_end`` s of ``runs`` (all :data:`SIGNALS`)."""
    out = {}
    with np.load(reference_path) as d:
        for r in runs:
            m = d[f"{r}__tout"][:, 0] <= t_end + 1e-12
            for k in SIGNALS:  # float32 but the time (the comparisons are at the per-mille level)
                x = d[f"{r}__{k}"][m]
                out[f"{r}__{k}"] = x.astype(np.float64 if k == "tout" else np.float32)
    np.savez_compressed(out_path, **out)
    return Path(out_path)


def relative_rms(ours, theirs, axis=0) -> np.ndarray:
    """``RMS(ours − theirs) / RMS(theirs)`` along ``axis``."""
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    return np.sqrt(np.mean((ours - theirs) ** 2, axis=axis)) / np.sqrt(np.mean(theirs**2, axis=axis))


def _resample(t, x, tu):
    x = np.asarray(x, float)
    return np.column_stack([np.interp(tu, t, x[:, k]) for k in range(x.shape[1])])


# ------------------------------------------------------------------------------ body
def body_acceleration(run: RecordedRun, *, with_limits: bool = True) -> np.ndarray:
    """Left-leg q̈ (n, 4) of our welded-trunk plant at the recorded (q, q̇) under the recorded
    muscle torques (+ the soft-limit torques of §2.5 unless ``with_limits=False``):

    .. math:: \\ddot q = M(q)^{-1}\\,(B(\\tau_{muscle} + \\tau_{limit}) + \\tau_g(q) - C(q, \\dot q)\\dot q)

    The trunk is welded, so the left leg does not feel the right leg's motion (held at the
    recorded angles, at rest).
    """

    b = DiagramBuilder()
    body = add_body(b, fixed_trunk=True, trunk_position_model=(0.0, 1.5, 0.0), ground=False)
    plant = body.plant
    ctx = plant.CreateDefaultContext()
    B = body.joint_torque_matrix()
    vi = body.v_joint_index
    out = np.empty((len(run.t), N_JOINTS_LEG))
    for k in range(len(run.t)):
        q8 = np.concatenate([run.q[k], run.q_right[k]])
        qd8 = np.concatenate([run.qd[k], np.zeros(N_JOINTS_LEG)])
        body.set_joint_state(ctx, q8, qd8)
        tau8 = run.muscle_torque[k].copy()
        if with_limits:
            tau8 = tau8 + joint_limit_torque(q8, qd8)
        M = plant.CalcMassMatrix(ctx)
        rhs = B @ tau8 + plant.CalcGravityGeneralizedForces(ctx) - plant.CalcBiasTerm(ctx)
        out[k] = np.linalg.solve(M, rhs)[vi[:N_JOINTS_LEG]]
    return out


# ------------------------------------------------------------------------------ planner
def _remaining(run: RecordedRun) -> tuple[np.ndarray, np.ndarray]:
    """(movement index, remaining movement time T − t_e) of every sample."""
    T = run.movement_time
    k = np.floor((run.t + 1e-9) / T).astype(int)
    return k, (k + 1) * T - run.t


def planner_jerk(run: RecordedRun, targets) -> np.ndarray:
    """Jerk ``6 a₃`` (n, 4) of the online planner (§6.4) at the recorded state, movement ``k``
    aiming at ``targets[k]`` (joint space, at rest), without the 0.03-s freeze (compare outside it)."""
    k, T = _remaining(run)
    tg = np.asarray(targets, float)[np.minimum(k, len(targets) - 1)]
    z = np.zeros_like(tg)
    a3, _, _ = minjerk.coefficients(run.q, run.qd, run.qdd, tg, z, z, np.maximum(T, 1e-6)[:, None])
    return 6.0 * a3


def recover_targets(run: RecordedRun, *, freeze: float = 0.04, skip_start: float = 0.005, knee_from_acceleration=True,
                    decimals: int | None = 4) -> np.ndarray:
    """Joint-space targets (n_movements, 4) that make the planner produce the recorded jerk.

    Inverts ``j = 6 a₃(q, q̇, q̈ → θ̃, 0, 0; T)`` per sample for θ̃ (the median over each movement,
    outside the last ``freeze`` s and the first ``skip_start`` s). The recorded jerk's knee channel
    is 0, so the knee jerk is taken as the time derivative of the recorded desired acceleration.
    """
    k, T = _remaining(run)
    j = run.jerk.copy()
    if knee_from_acceleration:
        dt = np.diff(run.t)
        da = np.diff(run.desired_acceleration[:, :N_JOINTS_LEG], axis=0) / np.maximum(dt, 1e-12)[:, None]
        j[:-1, 2] = da[:, 2]
        j[-1, 2] = 0.0
    Tc = T[:, None]
    d1 = -run.qd - run.qdd * Tc
    d2 = -run.qdd
    d0 = (j / 6.0 + 4.0 * d1 / Tc**2 - d2 / (2.0 * Tc)) * Tc**3 / 10.0
    x = d0 + run.q + run.qd * Tc + 0.5 * run.qdd * Tc**2
    ok = (T > freeze) & (run.t - k * run.movement_time > skip_start) & (np.r_[np.diff(run.t), 1.0] > 1e-6)
    out = np.array([np.median(x[ok & (k == m)], axis=0) for m in range(int(k.max()) + 1) if np.any(ok & (k == m))])
    return np.round(out, decimals) if decimals is not None else out


# ------------------------------------------------------------------------------ muscle path
@dataclass
class MusclePathReplay:
    """Result of :func:`muscle_path`, sampled at the replay period."""

    t: np.ndarray
    desired_torque: np.ndarray      # (n, 8) inverse dynamics τ̃
    distributed_torque: np.ndarray  # (n, 8) R F̃: what the distribution asks of the muscles
    muscle_torque: np.ndarray       # (n, 8) realised R F
    recorded_torque: np.ndarray     # (n, 8) the run's MuscleTorque, resampled

    def relative_error(self, t_from: float = 0.0, t_to: float = np.inf) -> np.ndarray:
        """Relative RMS error of the realised left-leg torque against the recorded one (4)."""
        m = (self.t >= t_from - 1e-12) & (self.t <= t_to + 1e-12)
        return relative_rms(self.muscle_torque[m, :N_JOINTS_LEG], self.recorded_torque[m, :N_JOINTS_LEG])


def muscle_path(run: RecordedRun, *, iterations: int = 6, exclude=(), udot_start: str = "zero", period: float = 1e-3,
                state_estimate_tau: float | None = None, t_end: float | None = None,
                reflex_hold: str = "zoh", activation_hold: str = "start") -> MusclePathReplay:
    """Our muscle path driven open loop by a recorded run, at ``period``.

    The recorded left-leg (q, q̇) and desired accelerations (resampled) drive, exactly as the
    diagram's blocks do in one period: the state estimate LPF (0.01 s) → :class:`InverseDynamics`
    (trunk welded at rest) → :func:`distribute_forces` (``iterations`` applications, muscles in
    ``exclude`` left out) → :func:`inverse_muscle` (with our muscles' f_l, f_v, l_ce) →
    :class:`StretchReflex` (u̇ filter started at zero state, or at u(0) for ``udot_start="u0"``)
    → :class:`MuscleBank`, whose l_mtu, v_mtu follow the recorded kinematics. The right leg is
    held at its first recorded posture at rest. ``reflex_hold="foh"``: the reflex's filters in
    first-order hold (:class:`StretchReflex`); ``activation_hold="midpoint"``: the muscles integrate
    the stimulation held at its mid-period value (:class:`walker.muscles.mtu.StimulationMidpoint`) —
    two of the holds of ``model: authors_fixed`` (the state estimate stays in zero-order hold here; the
    plant's ``torque_hold`` is not in an open loop). Returns the torques per sample.
    """
    if activation_hold not in ("start", "midpoint"):
        raise ValueError(f"activation_hold must be 'start' or 'midpoint', got {activation_hold!r}")
    if udot_start not in ("zero", "u0"):
        raise ValueError(f"udot_start must be 'zero' or 'u0', got {udot_start!r}")
    t_stop = run.t[-1] if t_end is None else min(t_end, run.t[-1])
    tu = np.arange(0.0, t_stop + 1e-12, period)
    q_l = _resample(run.t, run.q, tu)
    qd_l = _resample(run.t, run.qd, tu)
    acc = _resample(run.t, run.desired_acceleration, tu)
    rec = _resample(run.t, run.muscle_torque, tu)
    q_r = np.tile(run.q_right[0], (len(tu), 1))
    q8 = np.hstack([q_l, q_r])
    qd8 = np.hstack([qd_l, np.zeros_like(q_r)])

    plant, ctrl = make_controller_plant()
    inv_dyn = InverseDynamics(plant, ctrl.q_joint_index, ctrl.v_joint_index, ctrl.trunk, R_WM)
    base12 = np.array([0.0, 1.5, 0.0] + [0.0] * 9)
    reflex = StretchReflex(period=period, hold=reflex_hold)
    a_est = lowpass_coefficient(STATE_ESTIMATE_TAU if state_estimate_tau is None else state_estimate_tau, period)
    keep = excluded_columns(exclude)

    mc = muscle_constants()
    n = N_MUSCLES
    x_mus = np.concatenate([np.full(n, mc.pre_A), mtu_lengths(q8[0]) - mc.l_slack])
    est = np.concatenate([q8[0], qd8[0]])
    x_ref = None
    S_prev = None
    midpoint = StimulationMidpoint(period)
    out_des, out_dist, out_mus = (np.empty((len(tu), N_JOINTS)) for _ in range(3))
    for k in range(len(tu)):
        js = np.concatenate([q8[k], qd8[k]])
        geo = geometry_outputs(js)
        l_mtu, v_mtu = geo[:n], geo[n:2 * n]
        R = geo[2 * n:].reshape(N_JOINTS, n)
        F, f_l, f_v, v_ce = muscle_outputs(x_mus[:n], x_mus[n:], l_mtu)
        l_ce = x_mus[n:]
        tau_des = inv_dyn.torque(est[:N_JOINTS], est[N_JOINTS:], base12, acc[k])
        F_des = distribute_forces(tau_des, R * keep, iterations)
        _, u = inverse_muscle(F_des, f_l, f_v, l_ce)
        if x_ref is None:  # t = 0: the filters start at their inputs (the u̇ filter per udot_start)
            x_ref = np.concatenate([u, u if udot_start == "u0" else np.zeros(n), l_ce, v_ce])
            x_ref = x_ref - reflex._c * np.concatenate([u, u, l_ce, v_ce])
        S = reflex.stimulation(x_ref, u, l_ce, v_ce)
        out_des[k], out_dist[k], out_mus[k] = tau_des, R @ F_des, R @ F
        S_held = S
        if activation_hold == "midpoint":
            S_held = midpoint.held(S, S if S_prev is None else S_prev)
        S_prev = S
        x_mus = _muscle_state_step(x_mus, S_held, l_mtu, v_mtu, period, 1)
        x_ref = reflex.filter_step(x_ref, u, l_ce, v_ce)
        est = a_est * est + (1.0 - a_est) * js
    return MusclePathReplay(tu, out_des, out_dist, out_mus, rec)
