"""Names and numbers of the FlexibleWalker model: one source of truth.

Everything numeric comes from ``walker/data/flexiblewalker_params.json``, a copy of
``shared/reference/flexiblewalker_params.json`` (numbers read out of the authors'
MATLAB/Simulink model ``hendrikreimann/FlexibleWalker`` @ 1c34ee3, see
``MODEL_SPEC.md``). Nothing in this module is tuned.

Orderings (MODEL_SPEC, conventions paragraph):

* muscles per leg ``MUSCLES = (HAB, HAD, HFL, GLU, HAM, RF, VAS, BFSH, GAS, SOL, TA)``;
  22-vectors are ``[left 0..10, right 11..21]``;
* joints per leg ``JOINTS = (hip_pitch, hip_roll, knee, ankle)``;
  8-vectors are ``[L HP, L HR, L K, L A, R HP, R HR, R K, R A]``.

Angles are radians in the Geyer convention (MODEL_SPEC §2.3): hip pitch and knee
pi = straight (smaller = flexion), hip roll 0 = neutral (+ = abduction on both legs),
ankle pi/2 = neutral (larger = plantarflexion).
"""
from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA_DIR = Path(__file__).resolve().parent / "data"
PARAMS_FILE = DATA_DIR / "flexiblewalker_params.json"

LEGS = ("left", "right")
MUSCLES = ("HAB", "HAD", "HFL", "GLU", "HAM", "RF", "VAS", "BFSH", "GAS", "SOL", "TA")
JOINTS = ("hip_pitch", "hip_roll", "knee", "ankle")
N_MUSCLES_LEG = len(MUSCLES)
N_MUSCLES = 2 * N_MUSCLES_LEG
N_JOINTS_LEG = len(JOINTS)
N_JOINTS = 2 * N_JOINTS_LEG

#: "left_HAB", ..., "right_TA" -- the 22 channel names, in vector order.
MUSCLE_NAMES = tuple(f"{leg}_{m}" for leg in LEGS for m in MUSCLES)
#: "left_hip_pitch", ..., "right_ankle" -- the 8 joint names, in vector order.
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS)


def muscle_index(leg: str, muscle: str) -> int:
    """Index of ``muscle`` of ``leg`` in a 22-vector."""
    return LEGS.index(leg) * N_MUSCLES_LEG + MUSCLES.index(muscle)


def joint_index(leg: str, joint: str) -> int:
    """Index of ``joint`` of ``leg`` in an 8-vector."""
    return LEGS.index(leg) * N_JOINTS_LEG + JOINTS.index(joint)


@functools.lru_cache(maxsize=1)
def raw() -> dict:
    """The shipped parameter file as a dict (read once)."""
    with open(PARAMS_FILE) as f:
        return json.load(f)


@dataclass(frozen=True)
class MuscleConstants:
    """Per-muscle constants of MODEL_SPEC §3.1, as 22-vectors (left then right).

    Attributes are numpy arrays in SI units: ``F_max`` [N], ``l_opt`` [m],
    ``v_max`` [m/s], ``l_slack`` [m]; shared scalars ``tau_act`` [s], ``pre_A``,
    ``w``, ``c``, ``N``, ``K``, ``eps_ref``; stretch reflex ``K_l`` [1/m],
    ``K_v`` [s/m], ``h``.
    """

    F_max: np.ndarray
    l_opt: np.ndarray
    v_max: np.ndarray
    l_slack: np.ndarray
    tau_act: float
    pre_A: float
    w: float
    c: float
    N: float
    K: float
    eps_ref: float
    K_l: float
    K_v: float
    h: float


@functools.lru_cache(maxsize=1)
def muscle_constants() -> MuscleConstants:
    m = raw()["muscles"]
    leg = lambda key: np.array([float(m[key][name]) for name in MUSCLES])  # noqa: E731
    both = lambda key: np.concatenate([leg(key), leg(key)])  # noqa: E731
    sh = m["shared"]
    sr = m["stretch_reflex"]
    return MuscleConstants(
        F_max=both("Fmax_N"),
        l_opt=both("lopt_m"),
        v_max=both("vmax_m_per_s"),
        l_slack=both("lslack_m"),
        tau_act=float(sh["tauA_s"]),
        pre_A=float(sh["preA"]),
        w=float(sh["w"]),
        c=float(sh["c"]),
        N=float(sh["N"]),
        K=float(sh["K"]),
        eps_ref=float(sh["eref"]),
        K_l=float(sr["K_l_per_m"]),
        K_v=float(sr["K_v_s_per_m"]),
        h=float(sr["h"]),
    )


@dataclass(frozen=True)
class JointLimitConstants:
    """Soft joint limits of MODEL_SPEC §2.5 as 8-vectors (rad) plus k, w_max."""

    q_min: np.ndarray
    q_max: np.ndarray
    k: float
    w_max: float

    @property
    def range_of_motion(self) -> np.ndarray:
        """q_max - q_min per joint [rad]; the normaliser of every joint nRMSE."""
        return self.q_max - self.q_min


@functools.lru_cache(maxsize=1)
def joint_limits() -> JointLimitConstants:
    sl = raw()["joints"]["soft_limits"]
    qmin = np.array([sl[j]["min"] for j in JOINTS] * 2)
    qmax = np.array([sl[j]["max"] for j in JOINTS] * 2)
    return JointLimitConstants(qmin, qmax, float(sl["kStop_Nm_per_rad"]), float(sl["wMaxStop_rad_per_s"]))


def initial_joint_angles() -> np.ndarray:
    """q(0) of the walking model, MODEL_SPEC §2.9, as an 8-vector [rad]."""
    ic = raw()["initial_conditions"]
    return np.array([ic[leg][j] for leg in LEGS for j in JOINTS])


def reflex_parameters() -> np.ndarray:
    """The 53 optimised parameters p1..p53 (MODEL_SPEC §4.3); ``p[i-1]`` is p_i."""
    return np.array([p["value"] for p in raw()["reflex_params"]])


def mat_file(name: str) -> np.ndarray:
    """Content of one of the authors' ``init_*.mat`` files (MODEL_SPEC App. B)."""
    stem = name.removesuffix(".mat")
    entry = raw()["mat_files"][stem + ".mat"]
    key = "paramIC" if stem == "paramIC_02cm" else stem
    return np.atleast_1d(np.asarray(entry[key], dtype=float))
