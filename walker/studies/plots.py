"""Figures in the style of the paper (planned dashed, realised solid). Matplotlib, Agg."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..model.params import JOINTS  # noqa: E402

JOINT_LABELS = {"hip_pitch": "hip pitch", "hip_roll": "hip roll (+ abduction)", "knee": "knee", "ankle": "ankle (+ plantarflexion)"}
REALISED = dict(color="tab:blue", lw=1.2)
PLANNED = dict(color="k", ls="--", lw=0.9)


def _save(fig, path, dpi=120, title=None):
    """Finish a figure: optional suptitle, tight layout, write ``path``, close; returns the path."""
    if title is not None:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def ankle_paths(path, p_act, p_plan, title=""):
    """Paper Fig. 3: ankle paths in 3-D, side (sagittal) and top (horizontal) views.

    Positions are model axes relative to the trunk COM (x forward, y up, z right).
    """
    fig = plt.figure(figsize=(13, 4.4))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    ax.plot(p_plan[:, 0], p_plan[:, 2], p_plan[:, 1], **PLANNED, label="planned")
    ax.plot(p_act[:, 0], p_act[:, 2], p_act[:, 1], **REALISED, label="realised")
    ax.set_xlabel("x fwd [m]")
    ax.set_ylabel("z right [m]")
    ax.set_zlabel("y up [m]")
    ax.set_title("A  3-D view")
    ax.legend(loc="upper left", fontsize=8)
    for k, (i, j, name) in enumerate(((0, 1, "B  sagittal (side) view"), (0, 2, "C  horizontal (top) view"))):
        a = fig.add_subplot(1, 3, 2 + k)
        a.plot(p_plan[:, i], p_plan[:, j], **PLANNED)
        a.plot(p_act[:, i], p_act[:, j], **REALISED)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x forward [m]")
        a.set_ylabel("y up [m]" if j == 1 else "z right [m]")
        a.set_title(name)
        a.grid(alpha=0.3)
    return _save(fig, path, 120, title)


def joint_trajectories(path, t, q_act, q_plan, title="", t_window=None):
    """Paper Fig. 4: the four joints, planned (dashed) and realised (solid), in degrees."""
    fig, axes = plt.subplots(4, 1, figsize=(10, 8.5), sharex=True)
    m = np.ones_like(t, bool) if t_window is None else (t >= t_window[0]) & (t <= t_window[1])
    for k, (ax, j) in enumerate(zip(axes, JOINTS)):
        ax.plot(t[m], np.degrees(q_plan[m, k]), **PLANNED, label="planned")
        ax.plot(t[m], np.degrees(q_act[m, k]), **REALISED, label="realised")
        ax.set_ylabel(f"{JOINT_LABELS[j]}\n[deg]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path, 120, title)


def error_vs_movement_time(path, movement_time, nrmse: dict, nrmse_sd: dict | None = None, authors: dict | None = None, title=""):
    """Paper Fig. 5: joint nRMSE against movement time (mean ± SD over movements)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colors = dict(zip(JOINTS, ("tab:blue", "tab:orange", "tab:green", "tab:red")))
    for j in JOINTS:
        y = np.asarray(nrmse[j])
        ax.plot(movement_time, y, "-o", color=colors[j], ms=4, label=JOINT_LABELS[j])
        if nrmse_sd is not None:
            sd = np.asarray(nrmse_sd[j])
            ax.fill_between(movement_time, y - sd, y + sd, color=colors[j], alpha=0.12)
        if authors is not None:
            ax.plot(authors["movement_time_s"], authors["nrmse"][j], "x", color=colors[j], ms=7, mew=1.5)
    if authors is not None:
        ax.plot([], [], "kx", label="authors' model (same metric)")
    ax.axvspan(0.3, 0.5, color="0.9", zorder=0, label="walking range")
    ax.set_xlabel("movement time [s]")
    ax.set_ylabel("nRMSE (RMSE / range of motion)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path, 120)


def muscle_signals(path, t, stimulation, force, names, title=""):
    """Stimulation and force of the moving leg's muscles over time."""
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, n in enumerate(names):
        axes[0].plot(t, stimulation[:, k], lw=0.8, label=n)
        axes[1].plot(t, force[:, k], lw=0.8, label=n)
    axes[0].set_ylabel("stimulation S")
    axes[1].set_ylabel("MTU force [N]")
    axes[1].set_xlabel("time [s]")
    axes[0].legend(ncol=6, fontsize=7)
    for a in axes:
        a.grid(alpha=0.3)
    return _save(fig, path, 110, title)


def gait_cycle(path, gc: dict, human, summary: dict):
    """Paper Fig. 2: model joint angles over the gait cycle (mean ± SD across cycles, blue) beside the
    human reference ``human`` (a :class:`walker.studies.human_reference.HumanReference`: mean ± SD
    across participants, orange, where the reference has an SD)."""
    labels = {"hip_flexion": "hip flexion", "hip_adduction": "hip adduction", "knee_flexion": "knee flexion",
              "ankle_dorsiflexion": "ankle dorsiflexion"}
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    pct = gc["percent"]
    for ax, k in zip(axes, labels):
        if k in human.mean:
            h = human.mean[k]
            if k in human.sd:
                ax.fill_between(human.percent, h - human.sd[k], h + human.sd[k], color="tab:orange", alpha=0.25, lw=0)
            ax.plot(human.percent, h, color="tab:orange", lw=1.5,
                    label=f"human {human.name} (mean ± SD)" if human.sd else f"human {human.name} (mean)")
        m, sd = gc[k]
        ax.fill_between(pct, m - sd, m + sd, color="tab:blue", alpha=0.25, lw=0)
        ax.plot(pct, m, color="tab:blue", lw=1.5, label="model (mean ± SD)")
        nr = summary["joint_rmse_normalized"].get(k)
        paper = summary["paper"]["joint_rmse_normalized"].get(k)
        ax.set_title(f"{labels[k]}\nnRMSE {nr:.3f} (paper {paper})" if nr is not None
                     else f"{labels[k]}\n(not in the {human.name} reference)", fontsize=10)
        ax.set_xlabel("gait cycle [%] (left heel strike)")
        ax.set_ylabel("deg")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    sp = summary.get("speed_m_s")
    return _save(fig, path, 120, f"steady walking, {summary.get('n_cycles', 0)} cycles" + (f", {sp:.2f} m/s" if sp else "")
                 + f"; human reference {human.name}; + flexion, adduction, dorsiflexion")


def walking_timeseries(path, t, p_T, contact, angles: dict, summary: dict):
    """Trunk COM, foot contact and left-leg clinical angles over time."""
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    axes[0].plot(t, p_T[:, 0], label="x forward")
    axes[0].plot(t, p_T[:, 2], label="z right")
    axes[0].set_ylabel("trunk COM [m]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, p_T[:, 1], color="tab:green")
    axes[1].axhline(1.0, color="r", ls=":", lw=1)
    axes[1].set_ylabel("trunk height [m]")
    axes[2].fill_between(t, 0, contact[:, 0], step="post", alpha=0.5, label="left")
    axes[2].fill_between(t, 1.1, 1.1 + contact[:, 1], step="post", alpha=0.5, label="right")
    axes[2].set_ylabel("contact")
    axes[2].legend(fontsize=8)
    for k in ("hip_flexion_l", "knee_flexion_l", "ankle_dorsiflexion_l", "hip_adduction_l"):
        axes[3].plot(t, angles[k], lw=0.8, label=k)
    axes[3].set_ylabel("left leg [deg]")
    axes[3].legend(fontsize=7, ncol=4)
    axes[3].set_xlabel("time [s]")
    for a in axes:
        a.grid(alpha=0.3)
    title = "fell at t = %.2f s: %s" % (summary["fall_time_s"], summary["fall_reason"]) if summary["fell"] else "walked %.1f s" % summary["duration_s"]
    return _save(fig, path, 110, title)
