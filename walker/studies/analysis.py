"""Error measures used by every study — defined once, here.

Normalised root-mean-squared error (the paper's "normalized root-mean-squared-error"):

.. math::

    \\mathrm{nRMSE} = \\frac{\\sqrt{\\tfrac1n\\sum_k \\lVert x_k - \\tilde x_k\\rVert^2}}{\\mathrm{range}(\\tilde x)}

the RMSE between the realised ``x`` and the planned ``x̃`` divided by the range of
motion of the planned movement over the same window:

* joint angles (one joint at a time): ``range = max(x̃) − min(x̃)`` —
  :func:`joint_nrmse`;
* ankle paths (3-D): ``‖·‖`` is the Euclidean distance and the range is the diagonal of
  the planned path's bounding box — :func:`path_nrmse`.

The window is the one the paper reports: the whole 10-s trial for the sinusoid study,
each movement (then averaged over the 24 movements) for the centre-out ankle path, each
100-movement sequence for the random study. Applied to the authors' own fixed-trunk
outputs (``walker/model/data/authors_fixed_trunk.npz``) this definition gives 0.029 for the
centre-out ankle path (paper 0.028) and 0.024 / 0.020 / 0.027 / 0.083 for the sinusoid
joints (paper 0.022 / 0.018 / 0.029 / 0.09), which is how it was identified.
"""
from __future__ import annotations

import numpy as np



def rmse(actual, planned, axis=0) -> np.ndarray:
    """Root-mean-squared difference along ``axis``."""
    d = np.asarray(actual, float) - np.asarray(planned, float)
    return np.sqrt(np.mean(d * d, axis=axis))


def movement_range(planned, axis=0) -> np.ndarray:
    """Range of motion of a planned movement, ``max − min`` along ``axis``."""
    planned = np.asarray(planned, float)
    return planned.max(axis=axis) - planned.min(axis=axis)


def joint_nrmse(q_actual, q_planned) -> np.ndarray:
    """Per-joint nRMSE of (n, k) trajectories: RMSE ÷ range of the planned trajectory (nan if it does not move)."""
    rng = movement_range(q_planned)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rng > 1e-12, rmse(q_actual, q_planned) / rng, np.nan)


def path_nrmse(p_actual, p_planned) -> float:
    """nRMSE of a 3-D path (n, 3): Euclidean RMSE ÷ bounding-box diagonal of the planned path."""
    p_planned = np.asarray(p_planned, float)
    extent = path_extent(p_planned)
    err = np.linalg.norm(np.asarray(p_actual, float) - p_planned, axis=1)
    return float(np.sqrt(np.mean(err**2)) / extent) if extent > 1e-12 else float("nan")


def path_extent(p) -> float:
    """Diagonal of the bounding box of a path (n, 3) [m]."""
    p = np.asarray(p, float)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def path_length(p) -> float:
    """Arc length of a sampled path (n, 3) [m]."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(p, float), axis=0), axis=1)))


def pearson(x, y):
    """Pearson R and two-sided p-value (scipy.stats.pearsonr) of two samples."""
    from scipy.stats import pearsonr  # lazy: scipy.stats is a heavy import that only this statistic needs

    r = pearsonr(np.asarray(x, float), np.asarray(y, float))
    return float(r.statistic), float(r.pvalue)
