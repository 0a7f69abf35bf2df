"""Names and numbers of the FlexibleWalker model: one source of truth.

Everything numeric comes from ``walker/model/data/flexiblewalker_params.json``, a copy of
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

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .scenario import field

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


# --------------------------------------------------------------------------------------
# The 53 controller parameters as a typed scenario block (MODEL_SPEC §4.3)
# --------------------------------------------------------------------------------------
#: names of p1..p53 (``flexiblewalker_params.json``), in order
PARAM_NAMES = tuple(p["name"] for p in raw()["reflex_params"])

#: search bounds of each parameter ``(lo, hi)`` in its unit, what ``walker tune`` may explore and
#: a scenario may set. Rule: a reflex gain, offset or basis stimulation keeps its sign and stays
#: within 10× the authors' value (K_TA < 0 as built; a zero value gets (0, 1)); the balance gains
#: c_d, c_v lie in [0, 1] rad/m, rad/(m/s) (the paper's late lateral c_d = 0.30 lies inside, the
#: as-built 0.0155 too, §8 item 4); θ0 in [−0.5, 0.2] rad; the hip target offsets swh in ±1.2 rad;
#: the knee targets swk in [0.5, 3.3] rad (a bent to a straight knee, §2.3).
PARAM_BOUNDS = {
    'S0_HFL': (0.0, 0.00466988281946),  # p1 = 0.000466988 -
    'S0_GLU': (0.0, 0.0466883690863),  # p2 = 0.00466884 -
    'S0_HAM': (0.0, 0.41277347641782003),  # p3 = 0.0412773 -
    'S0_RF': (0.0, 0.0016496291522900002),  # p4 = 0.000164963 -
    'S0_VAS': (0.0, 0.60635070766417),  # p5 = 0.0606351 -
    'S0_BFSH': (0.0, 0.022872715745919998),  # p6 = 0.00228727 -
    'S0_GAS': (0.0, 0.057357831721620005),  # p7 = 0.00573578 -
    'S0_SOL': (0.0, 0.021129375856660002),  # p8 = 0.00211294 -
    'S0_TA': (0.0, 0.09377630083262),  # p9 = 0.00937763 -
    'G_GLU': (0.0, 0.00284465532182668),  # p10 = 0.000284466 1/N
    'G_VAS': (0.0, 0.00778987977161135),  # p11 = 0.000778988 1/N
    'G_SOL': (0.0, 0.00270358298897194),  # p12 = 0.000270358 1/N
    'G_HAM': (0.0, 0.00089277706753),  # p13 = 8.92777e-05 1/N
    'loff_BFSH_VAS': (0.0, 18.45748566401275),  # p14 = 1.84575 l_opt
    'K_BFSH_VAS': (0.0, 0.8245649264757899),  # p15 = 0.0824565 -
    'loff_BFSH': (0.0, 7.83773696247458),  # p16 = 0.783774 l_opt
    'K_BFSH': (0.0, 11.69770204813124),  # p17 = 1.16977 -
    'G_GAS': (0.0, 0.01420038692239),  # p18 = 0.00142004 1/N
    'kp_HFL': (0.0, 1.59928337005625),  # p19 = 0.159928 1/rad
    'kd_HFL': (0.0, 1.3038638978969899),  # p20 = 0.130386 s/rad
    'kp_GLU': (0.0, 4.86184074319788),  # p21 = 0.486184 1/rad
    'kd_GLU': (0.0, 1.28572131321746),  # p22 = 0.128572 s/rad
    'k_HAM_GLU': (0.0, 12.96062721553886),  # p23 = 1.29606 -
    'loff_TA': (0.0, 1.44232954682183),  # p24 = 0.144233 l_opt
    'K_TA': (-1.3610161296896601, 0.0),  # p25 = -0.136102 -
    'G_SOL_TA': (0.0, 0.0023920406453),  # p26 = 0.000239204 1/N
    'S0_HAB': (0.0, 0.05061548668064),  # p27 = 0.00506155 -
    'S0_HAD': (0.0, 0.018809521313479998),  # p28 = 0.00188095 -
    'G_HAB': (0.0, 0.00073220761435),  # p29 = 7.32208e-05 1/N
    'kp_HAB': (0.0, 35.62773360693282),  # p30 = 3.56277 1/rad
    'kd_HAB': (0.0, 6.27534849109971),  # p31 = 0.627535 s/rad
    'kp_HAD': (0.0, 3.57091904724399),  # p32 = 0.357092 1/rad
    'kd_HAD': (0.0, 1.13432802906987),  # p33 = 0.113433 s/rad
    'c_HAB_sw': (0.0, 12.95007406594453),  # p34 = 1.29501 -
    'c_HAD_sw': (0.0, 0.06093266691444),  # p35 = 0.00609327 -
    'c_HFL_from_swGLU': (0.0, 0.44768140516679),  # p36 = 0.0447681 -
    'c_HFL_from_swHAM': (0.0, 0.12115370232483999),  # p37 = 0.0121154 -
    'c_GLU_from_swHFL': (0.0, 0.19844772128168),  # p38 = 0.0198448 -
    'c_GLU_from_swRF': (0.0, 0.57719336660499),  # p39 = 0.0577193 -
    'c_HAM_from_M4GLU': (0.0, 13.03837761265876),  # p40 = 1.30384 -
    'theta0': (-0.5, 0.2),  # p41 = -0.127748 rad
    'cd_early': (0.0, 1.0),  # p42 = 0.470751 rad/m
    'cv_early': (0.0, 1.0),  # p43 = 0.173853 rad/(m/s)
    'cd_lat_early': (0.0, 1.0),  # p44 = 0.133702 rad/m
    'cv_lat_early': (0.0, 1.0),  # p45 = 0.309093 rad/(m/s)
    'cd_late': (0.0, 1.0),  # p46 = 0.298493 rad/m
    'cv_late': (0.0, 1.0),  # p47 = 0.196032 rad/(m/s)
    'cd_lat_late': (0.0, 1.0),  # p48 = 0.0155198 rad/m
    'cv_lat_late': (0.0, 1.0),  # p49 = 0.343119 rad/(m/s)
    'swh_early': (-1.2, 1.2),  # p50 = 0.4372 rad
    'swk_early': (0.5, 3.3),  # p51 = 2.0394 rad
    'swh_late': (-1.2, 1.2),  # p52 = -0.2062 rad
    'swk_late': (0.5, 3.3),  # p53 = 3.1154 rad
}

#: tuning groups (MODEL_SPEC §4.3 "group" column, merged): spec group -> tuning group
_TUNING_GROUP_OF = {
    "BasisStim": "basis",
    "CompliantLeg (M1)": "stance_reflexes",
    "PreventKneeOverextension (M2)": "stance_reflexes",
    "BalanceTrunk (M3)": "stance_reflexes",
    "FlexAnkle (M5)": "stance_reflexes",
    "CompensateSwing (M4)": "stance_reflexes",
    "LateralControl (coronal)": "lateral",
    "Theta0": "theta0",
    "Balance02 (early swing)": "balance",
    "Balance13 (late swing)": "balance",
    "Target02 (early swing)": "targets",
    "Target13 (late swing)": "targets",
}
#: ``{tuning group: [parameter name, ...]}`` in p-order: basis (p1–p9), stance_reflexes (the five
#: modules M1–M5: p10–p26, p36–p40), lateral (p27–p35), theta0 (p41), balance (p42–p49), targets
#: (p50–p53)
PARAM_GROUPS = {g: [p["name"] for p in raw()["reflex_params"] if _TUNING_GROUP_OF[p["group"]] == g]
                for g in dict.fromkeys(_TUNING_GROUP_OF.values())}

#: The 53 controller parameters p1..p53 of MODEL_SPEC §4.3 as a typed dataclass (field = spec name,
#: default = the authors' optimum, range = :data:`PARAM_BOUNDS`).
ControllerParams = dataclasses.make_dataclass(
    "ControllerParams",
    [(p["name"], float, field(float(p["value"]), range=PARAM_BOUNDS[p["name"]],
                              doc=f"p{p['index']}: {p['meaning']} [{p['unit']}]"))
     for p in raw()["reflex_params"]],
)
ControllerParams.__doc__ = "The authors' 53 optimised parameters (MODEL_SPEC §4.3), named as in flexiblewalker_params.json."
ControllerParams.__module__ = __name__  # so that scenarios pickle (make_dataclass would say "types")


def params_vector(p) -> np.ndarray:
    """p1..p53 of a :class:`ControllerParams` as an array (``p[i-1]`` is p_i)."""
    return np.array([getattr(p, n) for n in PARAM_NAMES])
