"""Gait analysis of a walking run (MODEL_SPEC §7.4, paper Fig. 2): gait events, markers,
clinical angles, spatio-temporal measures and strides against the human reference.

Joint angles are reported in the clinical convention (flexion, adduction, dorsiflexion
positive): hip flexion = 180° − qHP, hip adduction = −qHR, knee flexion = 180° − qK,
ankle dorsiflexion = 90° − qA (MODEL_SPEC App. C, with hip roll abduction-positive).

Joint RMSE against a human reference (:mod:`walker.studies.human_reference`, the one loader:
``fukuchi2018`` by default, all four joints with SDs; ``myoassist`` as an option, sagittal joints
only) is normalised by the human range of motion over the cycle:
``nRMSE = RMSE(model mean cycle − human mean) / (max − min of the human mean)``; a joint the
reference lacks is ``null``. The tuning's tracking term uses the same loader with
:func:`mean_stride`.
"""
from __future__ import annotations

import functools

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from ..body.plant import add_body
from ..model.params import LEGS, raw
from .human_reference import CLINICAL, DEFAULT_REFERENCE, human_reference, joint_nrmse


def heel_strikes(flag: np.ndarray, min_off_samples: int = 1) -> np.ndarray:
    """Sample indices of the heel strikes: rising edges of a contact flag that follow at
    least ``min_off_samples`` samples without contact (so a foot bouncing at touch-down,
    a lift of a few ms, is one strike, not two). The state machine itself sees the raw flag."""
    f = np.asarray(flag) > 0.5
    rise = np.flatnonzero(f[1:] & ~f[:-1]) + 1
    if min_off_samples <= 1 or len(rise) == 0:
        return rise
    fall = np.flatnonzero(~f[1:] & f[:-1]) + 1
    keep = []
    for r in rise:
        prev_fall = fall[fall < r]
        if len(prev_fall) == 0 or r - prev_fall[-1] >= min_off_samples or not keep and r == rise[0]:
            keep.append(r)
    return np.array(keep, int)


#: a foot must be off the ground this long before a new contact counts as a heel strike [s]
MIN_SWING_S = 0.1


def heel_strike_indices(contact_col, log_period: float) -> np.ndarray:
    """Heel strikes of one foot's logged contact flag, debounced by :data:`MIN_SWING_S` (the one
    gait-event rule of the project: gait analysis, tuning markers and the tracking cost use it)."""
    return heel_strikes(contact_col, max(int(round(MIN_SWING_S / log_period)), 1))


_BALL = np.asarray(raw()["body"]["foot"]["marker_ball_in_frame_m"], float)


@functools.lru_cache(maxsize=1)
def kinematics_body():
    """A floating-trunk :class:`walker.body.plant.Body` for kinematics of logged plant states (the
    walking plant's state layout; built once per process, used only through fresh contexts)."""
    return add_body(DiagramBuilder(), time_step=1e-3, fixed_trunk=False, ground=False)


def markers_at(body, states: np.ndarray, idx) -> np.ndarray:
    """(k, 7, 3) marker positions [Ball_R, ankle_R, hip_R, trunk COM, hip_L, Ball_L, ankle_L] (MODEL_SPEC §7.4)."""
    ctx = body.plant.CreateDefaultContext()
    nq = body.plant.num_positions()
    out = np.zeros((len(idx), 7, 3))
    for k, i in enumerate(idx):
        body.plant.SetPositions(ctx, states[i, :nq])
        kin = body.forward_kinematics(ctx)
        ball = [body._points_model(ctx, body.foot_frames[leg], _BALL[None])[0] for leg in LEGS]
        out[k] = [ball[1], kin.p_ankle[1], kin.p_hip[1], kin.p_trunk, kin.p_hip[0], ball[0], kin.p_ankle[0]]
    return out


def clinical_angles(q8: np.ndarray, leg: str = "left") -> dict:
    """Clinical joint angles [deg] of one leg from Geyer-convention q (n, 8)."""
    i = 0 if leg == "left" else 4
    return {
        "hip_flexion": np.degrees(np.pi - q8[:, i]),
        "hip_adduction": np.degrees(-q8[:, i + 1]),
        "knee_flexion": np.degrees(np.pi - q8[:, i + 2]),
        "ankle_dorsiflexion": np.degrees(np.pi / 2 - q8[:, i + 3]),
    }


def mean_stride(t, angles, heel_strikes, strides: int, samples: int = 100) -> np.ndarray:
    """Mean of the last ``strides`` strides between consecutive heel strikes, each resampled
    at ``samples`` points from 0 to 99 % of the stride: (samples, n_signals), or an empty
    array if fewer than two heel strikes are inside ``t``."""
    t = np.asarray(t, float)
    angles = np.asarray(angles, float).reshape(len(t), -1)
    hs = np.asarray([h for h in np.asarray(heel_strikes, float).ravel() if t[0] <= h <= t[-1]])
    if len(hs) < 2:
        return np.zeros((0, angles.shape[1]))
    hs = hs[-(strides + 1):]
    curves = []
    for a, b in zip(hs[:-1], hs[1:]):
        tt = a + (b - a) * np.arange(samples) / samples
        curves.append(np.column_stack([np.interp(tt, t, angles[:, k]) for k in range(angles.shape[1])]))
    return np.mean(curves, axis=0)


def analyse_gait(res, steady_after: float, reference: str = DEFAULT_REFERENCE) -> dict:
    """Spatio-temporal measures, gait cycles and joint nRMSE against the human reference ``reference``
    (a name of :data:`walker.studies.human_reference.REFERENCES`) of a
    :class:`walker.studies.walking.WalkResult` (its logs after ``steady_after`` [s])."""
    t, x = res.t, res.plant_state
    q8 = res.joint_angles
    contact = res.contact
    hs = {leg: heel_strike_indices(contact[:, k], res.log_period_s) for k, leg in enumerate(LEGS)}
    steady = {leg: v[t[v] >= steady_after] for leg, v in hs.items()}
    out = {"n_steps": int(len(hs["left"]) + len(hs["right"])), "steady_after_s": steady_after}
    all_hs = np.sort(np.concatenate([steady["left"], steady["right"]]))
    p_T = res.trunk_position  # trunk COM, model axes
    if len(all_hs) >= 3 and len(steady["left"]) >= 2:
        t0, t1 = t[all_hs[0]], t[all_hs[-1]]
        d = p_T[all_hs[-1]] - p_T[all_hs[0]]
        out["speed_m_s"] = float(np.hypot(d[0], d[2]) / (t1 - t0))
        out["cadence_steps_per_min"] = float(60.0 * (len(all_hs) - 1) / (t1 - t0))
        ank = markers_at(kinematics_body(), x, all_hs)[:, [1, 6], :]  # ankle R, ankle L
        left_set = set(steady["left"])
        heading = d[[0, 2]] / max(np.hypot(d[0], d[2]), 1e-9)
        lengths, widths = [], []
        for k in range(1, len(all_hs)):
            # the leg that struck now is the one whose ankle is further ahead
            a, b = ank[k], ank[k - 1]
            strike_left = all_hs[k] in left_set
            front = a[1] if strike_left else a[0]
            back = a[0] if strike_left else a[1]
            dv = (front - back)[[0, 2]]
            lengths.append(float(dv @ heading))
            widths.append(float(abs(dv[0] * -heading[1] + dv[1] * heading[0])))
        out["step_length_m"] = float(np.mean(lengths))
        out["step_width_m"] = float(np.mean(widths))
        L = steady["left"]
        fr = []
        for a, b in zip(L[:-1], L[1:]):
            fr.append(float(np.mean(contact[a:b, 0] > 0.5)))
        out["stance_fraction"] = float(np.mean(fr))
        both = (contact[:, 0] > 0.5) & (contact[:, 1] > 0.5)
        out["double_support_fraction"] = float(np.mean([np.mean(both[a:b]) for a, b in zip(L[:-1], L[1:])]))
        ang = clinical_angles(q8, "left")
        cycles = {k: [] for k in CLINICAL}
        pct = np.linspace(0, 100, 101)
        for a, b in zip(L[:-1], L[1:]):
            tt = np.linspace(t[a], t[b], 101)
            for k in CLINICAL:
                cycles[k].append(np.interp(tt, t[a : b + 1], ang[k][a : b + 1]))
        out["gait_cycle"] = {"percent": pct, **{k: (np.mean(v, axis=0), np.std(v, axis=0)) for k, v in cycles.items()}}
        out["n_cycles"] = len(L) - 1
        out["joint_rmse_normalized"] = joint_nrmse({k: out["gait_cycle"][k][0] for k in CLINICAL}, human_reference(reference))
    else:
        out.update(speed_m_s=None, cadence_steps_per_min=None, step_length_m=None, step_width_m=None, stance_fraction=None,
                   double_support_fraction=None,
                   joint_rmse_normalized={k: None for k in CLINICAL}, n_cycles=0, gait_cycle=None)
    return out
