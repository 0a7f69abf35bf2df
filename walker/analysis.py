"""Error measures used by every study — defined once, here.

Normalised root-mean-squared error (paper "normalized root-mean-squared-error"):

.. math::

    \\mathrm{nRMSE} = \\frac{\\sqrt{\\tfrac1n\\sum_k \\lVert x_k - \\tilde x_k\\rVert^2}}{\\mathrm{ROM}}

* joint angles: ``x`` realised, ``x̃`` planned, one joint at a time; ``ROM`` is the
  joint's range of motion, ``q_max − q_min`` of the soft joint limits (MODEL_SPEC §2.5:
  hip pitch 205°, hip roll 65°, knee 150°, ankle 60°) — :func:`joint_nrmse`;
* ankle paths (3-D): ``‖·‖`` is the Euclidean distance and ``ROM`` is the diagonal of
  the bounding box of the planned ankle path over the whole study, i.e. the extent of
  the workspace the study covers — :func:`path_nrmse`.
"""
from __future__ import annotations

import numpy as np

from .params import N_JOINTS_LEG, joint_limits


def rmse(actual, planned, axis=0) -> np.ndarray:
    """Root-mean-squared difference along ``axis``."""
    d = np.asarray(actual, float) - np.asarray(planned, float)
    return np.sqrt(np.mean(d * d, axis=axis))


def joint_range_of_motion(leg_only: bool = True) -> np.ndarray:
    """ROM per joint [rad] (4 for one leg, or 8)."""
    rom = joint_limits().range_of_motion
    return rom[:N_JOINTS_LEG] if leg_only else rom


def joint_nrmse(q_actual, q_planned) -> np.ndarray:
    """Per-joint nRMSE of (n, 4) leg-joint trajectories, normalised by the joint ROM."""
    return rmse(q_actual, q_planned) / joint_range_of_motion()


def path_nrmse(p_actual, p_planned, extent=None) -> float:
    """nRMSE of a 3-D path (n, 3); ``extent`` defaults to the planned path's bounding-box diagonal."""
    p_planned = np.asarray(p_planned, float)
    if extent is None:
        extent = path_extent(p_planned)
    err = np.linalg.norm(np.asarray(p_actual, float) - p_planned, axis=1)
    return float(np.sqrt(np.mean(err**2)) / extent)


def path_extent(p) -> float:
    """Diagonal of the bounding box of a path (n, 3) [m]."""
    p = np.asarray(p, float)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def path_length(p) -> float:
    """Arc length of a sampled path (n, 3) [m]."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(p, float), axis=0), axis=1)))


def pearson(x, y):
    """Pearson R and two-sided p-value (scipy.stats.pearsonr) of two samples."""
    from scipy.stats import pearsonr

    r = pearsonr(np.asarray(x, float), np.asarray(y, float))
    return float(r.statistic), float(r.pvalue)
