r"""Muscles: musculoskeletal geometry, Hill-type MTU dynamics and their Drake blocks.

The 22 muscle-tendon units (MTUs) of MODEL_SPEC §3 -- 11 per leg, identical for both legs,
Geyer & Herr (2010) form -- in two layers:

* **Pure numeric kernels** (``numba.njit(cache=True)``, no Drake), testable alone and
  callable from other compiled code:

  - :func:`mtu_lengths` ``(q8) -> l_mtu`` [m] (22), §3.2;
  - :func:`mtu_velocities` ``(q8, qd8) -> v_mtu`` [m/s] (22), its exact time derivative;
  - :func:`moment_arm_matrix` ``(q8) -> R`` [m] (8 × 22) with ``tau = R @ F``, §3.2;
  - :func:`muscle_outputs` ``(A, l_ce, l_mtu) -> (F, f_l, f_v, v_ce)``, §3.3;
  - :func:`muscle_step` ``(A, l_ce, S, l_mtu, v_mtu, dt, n_sub) -> (A_next, l_ce_next)``,
    one period of the muscle states, §3.3.

* **Drake blocks** (``LeafSystem``): :class:`MusculoskeletalGeometry` (joint state → MTU
  lengths, velocities, moment arms), :class:`MuscleBank` (discrete states ``[A, l_ce]``,
  outputs force, fibre length/velocity, f_l, f_v, activation) and :class:`MuscleTorques`
  (``tau = R F``).

Conventions (MODEL_SPEC, conventions paragraph): 22-vectors are ``[left HAB..TA, right
HAB..TA]`` (:data:`walker.model.params.MUSCLE_NAMES`); 8-vectors of joints are ``[L hip_pitch,
L hip_roll, L knee, L ankle, R ...]`` (:data:`walker.model.params.JOINT_NAMES`); angles are in
the Geyer convention (MODEL_SPEC §2.3, hip roll abduction-positive on both legs), so both
legs use the same formulas. SI units throughout.

Every number comes from :mod:`walker.model.params`. The parameter arrays below are built once at
import and *frozen into the compiled kernels* (numba treats global arrays as compile-time
constants). Because numba's on-disk cache does not notice a change of those globals, a
checksum of the frozen values is compared with the current ones at import and the kernels
are recompiled if they differ.
"""
from __future__ import annotations

import warnings

import numba
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..model import params as _params

__all__ = [
    "DEFAULT_SUBSTEPS",
    "F_MAX",
    "L_OPT",
    "L_SLACK",
    "V_MAX",
    "MuscleBank",
    "MuscleTorques",
    "MusculoskeletalGeometry",
    "moment_arm_matrix",
    "mtu_lengths",
    "mtu_velocities",
    "muscle_outputs",
    "muscle_step",
]

N_MUSCLES = _params.N_MUSCLES  # 22
N_JOINTS = _params.N_JOINTS  # 8

# ---------------------------------------------------------------------------------------
# Parameters (MODEL_SPEC §3.1), module-level constants frozen into the kernels.
# ---------------------------------------------------------------------------------------


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


_MC = _params.muscle_constants()
_SHARED = _params.raw()["muscles"]["shared"]

#: Maximum isometric force F_max [N], 22-vector.
F_MAX = _frozen(_MC.F_max.astype(float))
#: Optimal fibre length l_opt [m], 22-vector.
L_OPT = _frozen(_MC.l_opt.astype(float))
#: Maximum shortening velocity v_max [m/s], 22-vector.
V_MAX = _frozen(_MC.v_max.astype(float))
#: Tendon slack length l_slack [m], 22-vector.
L_SLACK = _frozen(_MC.l_slack.astype(float))

TAU_ACT = float(_MC.tau_act)  # activation time constant tau_A [s]
FL_WIDTH = float(_MC.w)  # w, width of the force-length curve (in l_opt)
LN_FL_C = float(np.log(_MC.c))  # ln(c), c = f_l at l~ = 1 +- w
FV_N = float(_MC.N)  # N, eccentric force enhancement
FV_K = float(_MC.K)  # K, curvature of the force-velocity law
FV_ECC = float(_SHARED["fv_eccentric_curvature_factor"])  # 7.56 (eccentric curvature)
FV_SLOPE_ABOVE_N = float(_SHARED["fv_over_N_slope"])  # 0.01 (regularisation above N)
FV_EPS = float(_SHARED["eps_denominator"])  # eps = 2.22e-16 in the f_v denominator
EPS_REF = float(_MC.eps_ref)  # tendon reference strain

# Muscle-joint pairs of MODEL_SPEC §3.2 (14 per leg), one row per pair.
_pair_rows = []
for _leg in _params.LEGS:
    for _m in _params.MUSCLES:
        for _att in _params.raw()["muscles"]["attachments"][_m]:
            _poly = _att["type"] == "cosine_polynomial"
            if _att["type"] not in ("constant", "cosine_polynomial"):
                raise ValueError(f"unknown moment-arm type {_att['type']!r} for {_m}")
            if _att["moment_sign"] != -_att["dl_sign"]:
                raise ValueError(f"{_m}-{_att['joint']}: moment_sign must be -dl_sign (§3.2)")
            _pair_rows.append(
                (
                    _params.muscle_index(_leg, _m),
                    _params.joint_index(_leg, _att["joint"]),
                    1 if _poly else 0,
                    float(_att["dl_sign"]),
                    float(_att["rho"]),
                    0.0 if _poly else float(_att["r0"]),
                    float(_att["qRef"]),
                    float(_att["rMx"]) if _poly else 0.0,
                    float(_att["qMx"]) if _poly else 0.0,
                    float(_att["c0"]) if _poly else 0.0,
                    float(_att["c1"]) if _poly else 0.0,
                )
            )
_pairs = list(zip(*_pair_rows))
N_PAIRS = len(_pair_rows)  # 28
PAIR_MUSCLE = _frozen(np.array(_pairs[0], dtype=np.int64))  # index into the 22-vector
PAIR_JOINT = _frozen(np.array(_pairs[1], dtype=np.int64))  # index into the 8-vector
PAIR_POLY = _frozen(np.array(_pairs[2], dtype=np.int64))  # 1 = cosine polynomial, 0 = constant
PAIR_SIGMA = _frozen(np.array(_pairs[3]))  # sigma (+1: lengthens when q increases)
PAIR_RHO = _frozen(np.array(_pairs[4]))  # pennation factor rho (length only)
PAIR_R0 = _frozen(np.array(_pairs[5]))  # constant moment arm r0 [m]
PAIR_QREF = _frozen(np.array(_pairs[6]))  # reference angle q_ref [rad]
PAIR_RMX = _frozen(np.array(_pairs[7]))  # polynomial: maximum arm r_Mx [m]
PAIR_QMX = _frozen(np.array(_pairs[8]))  # polynomial: angle of maximum arm q_Mx [rad]
PAIR_C0 = _frozen(np.array(_pairs[9]))  # polynomial: c0 [m/rad^2]
PAIR_C1 = _frozen(np.array(_pairs[10]))  # polynomial: c1 [m]
del _pairs, _pair_rows, _leg, _m, _att, _poly

# reciprocals used by the inner loop
_INV_L_OPT = _frozen(1.0 / L_OPT)
_INV_L_SLACK = _frozen(1.0 / L_SLACK)
_INV_W = 1.0 / FL_WIDTH
_INV_EPS_REF = 1.0 / EPS_REF
_INV_N_MINUS_1 = 1.0 / (FV_N - 1.0)

_SQRT_HALF = float(np.sqrt(0.5))
#: SDIRK2 diagonal coefficient gamma = 1 - 1/sqrt(2) (Alexander 1977).
SDIRK_GAMMA = 1.0 - _SQRT_HALF
_NEWTON_XTOL = 1e-10  # [m] Newton step at which l_ce is accepted (F error < 1e-7 F_max)
_NEWTON_MAXIT = 100

#: Default number of implicit (SDIRK2) substeps per 1 ms period, see :func:`muscle_step`.
DEFAULT_SUBSTEPS = 1

# ---------------------------------------------------------------------------------------
# Geometry kernels (MODEL_SPEC §3.2)
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _pair_f_and_r(k, q):
    """Length function f(q) [m] (without sigma*rho) and moment arm r(q) = f'(q) [m]."""
    if PAIR_POLY[k] == 1:
        d = q - PAIR_QMX[k]
        f = PAIR_C1[k] + PAIR_RMX[k] * q - PAIR_C0[k] / 3.0 * d * d * d
        r = PAIR_RMX[k] - PAIR_C0[k] * d * d
    else:
        f = PAIR_R0[k] * (q - PAIR_QREF[k])
        r = PAIR_R0[k]
    return f, r


@numba.njit(cache=True)
def mtu_lengths(q8):
    r"""MTU lengths from joint angles, MODEL_SPEC §3.2.

    .. math::
        l_{mtu,i} = l_{opt,i} + l_{slack,i} + \sum_j \sigma_{ij}\,\rho_{ij}\,\Delta_{ij}(q_j),
        \qquad
        \Delta_{ij} = \begin{cases}
            r_0 (q_j - q_{ref}) & \text{constant arm} \\
            c_1 + r_{Mx} q_j - \tfrac{c_0}{3}(q_j - q_{Mx})^3 & \text{cosine polynomial}
        \end{cases}

    with :math:`c_0 = (r_{Mx}-r_{Mn})/(q_{Mn}-q_{Mx})^2` and :math:`c_1` such that
    :math:`\Delta(q_{ref}) = 0`; pennation :math:`\rho` enters the length only.

    Args:
        q8: joint angles [rad], Geyer convention (§2.3), ``[L HP, L HR, L K, L A, R ...]``.
    Returns:
        ``l_mtu`` [m], 22-vector ``[left HAB..TA, right HAB..TA]``.
    """
    l = L_OPT + L_SLACK
    for k in range(N_PAIRS):
        f, _ = _pair_f_and_r(k, q8[PAIR_JOINT[k]])
        l[PAIR_MUSCLE[k]] += PAIR_SIGMA[k] * PAIR_RHO[k] * f
    return l


@numba.njit(cache=True)
def mtu_velocities(q8, qd8):
    r"""MTU lengthening velocities, the exact time derivative of :func:`mtu_lengths`, §3.2.

    .. math::
        v_{mtu,i} = \sum_j \sigma_{ij}\,\rho_{ij}\,r_{ij}(q_j)\,\dot q_j,
        \qquad r = r_0 \;\text{or}\; r_{Mx} - c_0 (q - q_{Mx})^2

    Args:
        q8: joint angles [rad]; qd8: joint rates [rad/s] (Geyer convention, 8-vectors).
    Returns:
        ``v_mtu`` [m/s], 22-vector (positive = lengthening).
    """
    v = np.zeros(N_MUSCLES)
    for k in range(N_PAIRS):
        j = PAIR_JOINT[k]
        _, r = _pair_f_and_r(k, q8[j])
        v[PAIR_MUSCLE[k]] += PAIR_SIGMA[k] * PAIR_RHO[k] * r * qd8[j]
    return v


@numba.njit(cache=True)
def moment_arm_matrix(q8):
    r"""Moment-arm matrix ``R`` (8 × 22) with joint torques :math:`\tau = R F`, §3.2.

    .. math::
        R_{ji} = -\sigma_{ij}\, r_{ij}(q_j)
        \;=\; -\frac{1}{\rho_{ij}}\frac{\partial l_{mtu,i}}{\partial q_j}

    Pennation does **not** enter the torque. Block-diagonal per leg; e.g. the left hip-pitch
    row is ``[0, 0, -0.08, +0.08, +0.08, -0.08, 0, ...]`` (HFL flexes, GLU and HAM extend,
    RF flexes). ``R`` equals the transpose of the spec's 22 × 8 ``C`` matrix (§1.3).

    Args:
        q8: joint angles [rad] (Geyer convention, 8-vector).
    Returns:
        ``R`` [m], shape (8, 22).
    """
    R = np.zeros((N_JOINTS, N_MUSCLES))
    for k in range(N_PAIRS):
        j = PAIR_JOINT[k]
        _, r = _pair_f_and_r(k, q8[j])
        R[j, PAIR_MUSCLE[k]] = -PAIR_SIGMA[k] * r
    return R


#: size of :func:`geometry_outputs`: l_mtu (22), v_mtu (22), R (8 × 22)
GEOMETRY_SIZE = 2 * N_MUSCLES + N_JOINTS * N_MUSCLES


@numba.njit(cache=True)
def geometry_outputs(joint_state):
    """``[mtu_lengths(q), mtu_velocities(q, q̇), moment_arm_matrix(q).ravel()]`` (220) of
    ``joint_state`` = [q8, q̇8]."""
    q, qd = joint_state[:N_JOINTS], joint_state[N_JOINTS:]
    out = np.empty(GEOMETRY_SIZE)
    l_mtu = mtu_lengths(q)
    v_mtu = mtu_velocities(q, qd)
    R = moment_arm_matrix(q)
    for i in range(N_MUSCLES):  # explicit copies: numba's slice assignment costs seconds to compile
        out[i] = l_mtu[i]
        out[N_MUSCLES + i] = v_mtu[i]
    for j in range(N_JOINTS):
        for i in range(N_MUSCLES):
            out[2 * N_MUSCLES + N_MUSCLES * j + i] = R[j, i]
    return out


# ---------------------------------------------------------------------------------------
# Muscle dynamics kernels (MODEL_SPEC §3.3)
# ---------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _fv_inverse(fv):
    """Inverse force-velocity law g(f_v) -> v~ (units of v_max) and dg/df_v, §3.3."""
    if fv <= 1.0:
        q = 1.0 / (1.0 + FV_K * fv)
        return (fv - 1.0) * q, (1.0 + FV_K) * q * q
    if fv <= FV_N:
        x = (fv - FV_N) * _INV_N_MINUS_1
        q = 1.0 / (1.0 - FV_ECC * FV_K * x)
        return (x + 1.0) * q, (1.0 + FV_ECC * FV_K) * q * q * _INV_N_MINUS_1
    return 1.0 + FV_SLOPE_ABOVE_N * (fv - FV_N), FV_SLOPE_ABOVE_N


@numba.njit(cache=True)
def _muscle_state(i, A, l_ce, l_mtu):
    """All algebraic quantities of muscle i, and d v_ce / d l_ce for the Newton solver.

    Returns ``(f_se, f_l, f_v, v_ce, dv_ce_dl_ce)``; see :func:`muscle_outputs`. Written
    with precomputed reciprocals (this function is the inner loop of :func:`muscle_step`).
    """
    inv_lopt = _INV_L_OPT[i]
    inv_lslack = _INV_L_SLACK[i]
    # series elastic element (tendon)
    strain = (l_mtu - l_ce) * inv_lslack - 1.0
    if strain > 0.0:
        e = strain * _INV_EPS_REF
        f_se = e * e
        d_fse = -2.0 * e * _INV_EPS_REF * inv_lslack
    else:
        f_se = 0.0
        d_fse = 0.0
    lt = l_ce * inv_lopt
    # force-length relation
    u = (lt - 1.0) * _INV_W
    au = abs(u)
    f_l = np.exp(LN_FL_C * au * au * au)
    d_fl = f_l * LN_FL_C * 3.0 * u * au * _INV_W * inv_lopt
    # parallel elastic element (beyond l_opt)
    if u > 0.0:
        f_pe = u * u
        d_fpe = 2.0 * u * _INV_W * inv_lopt
    else:
        f_pe = 0.0
        d_fpe = 0.0
    # buffer elasticity (below (1 - w) l_opt)
    b = (lt - (1.0 - FL_WIDTH)) * (2.0 * _INV_W)
    if b < 0.0:
        f_be = b * b
        d_fbe = 4.0 * b * _INV_W * inv_lopt
    else:
        f_be = 0.0
        d_fbe = 0.0
    inv_den = 1.0 / (A * f_l + f_pe + FV_EPS)
    f_v = (f_se + f_be) * inv_den
    d_fv = (d_fse + d_fbe - f_v * (A * d_fl + d_fpe)) * inv_den
    g, dg = _fv_inverse(f_v)
    return f_se, f_l, f_v, V_MAX[i] * g, V_MAX[i] * dg * d_fv


@numba.njit(cache=True)
def muscle_outputs(A, l_ce, l_mtu):
    r"""Algebraic muscle outputs from the states, Geyer & Herr (2010), MODEL_SPEC §3.3.

    With :math:`\tilde l = l_{ce}/l_{opt}` and :math:`\tilde l_{se} = (l_{mtu}-l_{ce})/l_{slack}`:

    .. math::
        f_{se} &= \left(\frac{\tilde l_{se}-1}{\varepsilon_{ref}}\right)^2 [\tilde l_{se}>1],
        \qquad
        f_l = \exp\!\left(\ln c\,\left|\frac{\tilde l-1}{w}\right|^3\right), \\
        f_{pe} &= \left(\frac{\tilde l-1}{w}\right)^2 [\tilde l>1],
        \qquad
        f_{be} = \left(\frac{\tilde l-(1-w)}{w/2}\right)^2 [\tilde l<1-w], \\
        f_v &= \frac{f_{se}+f_{be}}{A f_l + f_{pe} + \epsilon},\quad \epsilon = 2.22\cdot10^{-16},
        \qquad
        v_{ce} = v_{max}\, g(f_v), \qquad F = F_{max} f_{se},

    where the inverse force-velocity law :math:`g` (units of :math:`v_{max}`) is

    .. math::
        g(f_v) = \begin{cases}
            \dfrac{f_v-1}{1+K f_v} & f_v \le 1 \quad\text{(concentric)}\\[1ex]
            \dfrac{x+1}{1-7.56 K x},\; x = \dfrac{f_v-N}{N-1} & 1 < f_v \le N
                \quad\text{(eccentric)}\\[1ex]
            1 + 0.01 (f_v - N) & f_v > N \quad\text{(regularisation)}
        \end{cases}

    Args:
        A: activations [-]; l_ce: fibre lengths [m]; l_mtu: MTU lengths [m] (22-vectors).
    Returns:
        ``(F, f_l, f_v, v_ce)``: MTU force [N], force-length factor [-], force-velocity
        factor [-] (the PE is scaled by it, as in Geyer & Herr), fibre velocity [m/s]
        (negative = shortening).
    """
    n = A.shape[0]
    F = np.empty(n)
    f_l = np.empty(n)
    f_v = np.empty(n)
    v_ce = np.empty(n)
    for i in range(n):
        f_se, f_l[i], f_v[i], v_ce[i], _ = _muscle_state(i, A[i], l_ce[i], l_mtu[i])
        F[i] = F_MAX[i] * f_se
    return F, f_l, f_v, v_ce


@numba.njit(cache=True)
def _solve_implicit(i, a, b, A, l_mtu, y):
    """Solve ``y - a v_ce(A, y, l_mtu) = b`` for the fibre length y of muscle i (a > 0).

    Safeguarded scalar Newton. Since ``v_ce >= -v_max`` the residual r(y) is <= 0 at
    ``lo = b - a v_max``; every evaluation tightens the bracket ``[lo, hi]`` by the sign of
    r. A Newton step that leaves the bracket (or meets r' <= 0) is replaced by bisection,
    or, while no point with r > 0 is known yet, by the over-relaxed fixed-point step
    ``y - 2 r`` (which brackets the root when v_ce is non-increasing in l_ce).
    """
    lo = b - a * V_MAX[i]
    hi = np.inf
    if not y > lo:  # also catches NaN guesses
        y = lo
    for _ in range(_NEWTON_MAXIT):
        _, _, _, v, dv = _muscle_state(i, A, y, l_mtu)
        r = y - a * v - b
        if r == 0.0:
            return y
        if r < 0.0:
            lo = y
        else:
            hi = y
        dr = 1.0 - a * dv
        y_new = y - r / dr if dr > 0.0 else np.nan
        if not (lo < y_new < hi):
            y_new = y - 2.0 * r if hi == np.inf else 0.5 * (lo + hi)
        if abs(y_new - y) <= _NEWTON_XTOL:
            return y_new
        y = y_new
    return y


@numba.njit(cache=True)
def muscle_step(A, l_ce, S, l_mtu, v_mtu, dt, n_sub):
    r"""Advance activation and fibre length of all muscles over one period, §3.3.

    Stimulation ``S`` is held over the period and the MTU length moves linearly,
    :math:`l_{mtu}(t) = l_{mtu} + v_{mtu} t`, :math:`0 \le t \le dt`.

    *Activation* is integrated exactly,

    .. math:: \dot A = (S - A)/\tau_A \;\Rightarrow\; A(t) = S + (A_0 - S)\,e^{-t/\tau_A}.

    *Fibre length*, :math:`\dot l_{ce} = v_{ce}(A(t), l_{ce}, l_{mtu}(t))` (see
    :func:`muscle_outputs`), is stiff: through the tendon (:math:`\varepsilon_{ref} = 4\%`
    of short slack lengths) and the steep eccentric branch of the force-velocity law its
    time constant falls to microseconds at low activation. It is integrated with ``n_sub``
    substeps of the two-stage, L-stable, stiffly accurate, second-order SDIRK2 method
    (Alexander 1977; :math:`\gamma = 1 - 1/\sqrt 2`, :math:`h = dt/n_{sub}`):

    .. math::
        Y_1 &= l_n + \gamma h\, v_{ce}(t_n + \gamma h, Y_1) \\
        l_{n+1} = Y_2 &= l_n + (1-\gamma) h\, k_1 + \gamma h\, v_{ce}(t_n + h, Y_2),
        \qquad k_1 = (Y_1 - l_n)/(\gamma h),

    each stage a scalar implicit equation per muscle solved by safeguarded Newton with a
    bracketing fallback (:func:`_solve_implicit`), so it cannot diverge.

    Accuracy and cost (measured on the development machine, drake 1.51.1 / numba 0.68).
    Error = max over time and muscles of :math:`|F - F_{ref}|/F_{max}`, with
    :math:`F_{ref}` from scipy Radau (rtol 1e-9, atol 1e-12) of the continuous ODE under
    the same sampled stimulation; stress set = 60 runs of 1 s for all 22 muscles (MTU
    stretch 1 and 3 cm at 1 and 2 Hz, two phases; stimulation ramp, 0.01 <-> 1 steps,
    50 ms bursts, constant 0.01; tendon-slack and loaded starts); µs = one call for all
    22 muscles at dt = 1 ms inside compiled code (add ≈ 1.6 µs numba dispatch when
    called from Python):

    =================  =====  ==============  ================  ========
    scheme             n_sub  solves/period   stress-set error  µs/call
    =================  =====  ==============  ================  ========
    backward Euler     1      1               6.7 %             3.7
    backward Euler     2      2               3.5 %             5.7
    backward Euler     4      4               1.8 %             9.7
    TR-BDF2            1      2               2.7 %             --
    TR-BDF2            2      4               1.3 %             --
    **SDIRK2**         **1**  2               **2.1 %**         **5.4**
    SDIRK2             2      4               0.83 %            9.6
    SDIRK2             3      6               0.50 %            13.7
    =================  =====  ==============  ================  ========

    The worst SDIRK2 errors are 1-2 ms transients right after a 1 -> 0.01 stimulation
    drop while the muscle is stretched at ~N F_max (f_v crosses into the steep eccentric
    branch). On the stretch-and-activate test of ``tests/test_muscles.py`` the default
    gives 0.8 % worst (explicit Euler at 5 kHz: 5 % on HAB). :data:`DEFAULT_SUBSTEPS` = 1
    SDIRK2 step per 1 ms is the cheapest setting below 3 % F_max on the stress set
    (margin 1.4 there, 3.6 on the test); use ``n_sub = 2`` for a 3.6x margin on the
    stress set at 1.8x the cost. The Newton tolerance (1e-10 m on l_ce) keeps the solver
    error below 1e-7 F_max.

    Args:
        A: activations [-]; l_ce: fibre lengths [m]; S: stimulations [-], held;
        l_mtu: MTU lengths [m] and v_mtu: MTU velocities [m/s] at the start of the period
        (22-vectors); dt: period [s]; n_sub: number of SDIRK2 substeps (>= 1).
    Returns:
        ``(A_next, l_ce_next)`` at the end of the period (new arrays).
    """
    n = A.shape[0]
    A_next = np.empty(n)
    l_next = np.empty(n)
    h = dt / n_sub
    gh = SDIRK_GAMMA * h
    decay_dt = np.exp(-dt / TAU_ACT)
    for i in range(n):
        s = S[i]
        dA0 = A[i] - s
        y = l_ce[i]
        # slope at the start of the period: predictor of the first stage
        _, _, _, slope, _ = _muscle_state(i, A[i], y, l_mtu[i])
        for k in range(n_sub):
            t1 = k * h + gh
            t2 = (k + 1) * h
            Y1 = _solve_implicit(
                i, gh, y, s + dA0 * np.exp(-t1 / TAU_ACT), l_mtu[i] + v_mtu[i] * t1, y + gh * slope
            )
            k1 = (Y1 - y) / gh
            b2 = y + (h - gh) * k1
            Y2 = _solve_implicit(
                i, gh, b2, s + dA0 * np.exp(-t2 / TAU_ACT), l_mtu[i] + v_mtu[i] * t2, y + h * k1
            )
            slope = (Y2 - b2) / gh  # = v_ce(t2, Y2), first-same-as-last
            y = Y2
        A_next[i] = s + dA0 * decay_dt
        l_next[i] = y
    return A_next, l_next


# ---------------------------------------------------------------------------------------
# Guard against a numba cache compiled with other parameter values.
# ---------------------------------------------------------------------------------------

_ALL_PARAMETERS = _frozen(
    np.concatenate(
        [
            F_MAX, L_OPT, V_MAX, L_SLACK,
            [TAU_ACT, FL_WIDTH, LN_FL_C, FV_N, FV_K, FV_ECC, FV_SLOPE_ABOVE_N, FV_EPS, EPS_REF],
            PAIR_MUSCLE, PAIR_JOINT, PAIR_POLY, PAIR_SIGMA, PAIR_RHO, PAIR_R0, PAIR_QREF,
            PAIR_RMX, PAIR_QMX, PAIR_C0, PAIR_C1,
        ]
    ).astype(float)
)  # fmt: skip


@numba.njit(cache=True)
def _checksum(x):
    s = 0.0
    for k in range(x.shape[0]):
        s += x[k] * (1.0 + 0.6180339887498949 * k)
    return s


@numba.njit(cache=True)
def _frozen_checksum():
    """Checksum of the parameter values frozen into this module's compiled kernels."""
    return _checksum(_ALL_PARAMETERS)


_KERNELS = (
    _pair_f_and_r, mtu_lengths, mtu_velocities, moment_arm_matrix, _fv_inverse, _muscle_state,
    muscle_outputs, _solve_implicit, muscle_step, _checksum, _frozen_checksum,
)  # fmt: skip
if _frozen_checksum() != _checksum(np.array(_ALL_PARAMETERS)):  # pragma: no cover
    # only after a parameter change: the cached machine code holds the old values
    warnings.warn("walker.muscles.mtu: numba cache built with other parameters; recompiling")
    for _kernel in _KERNELS:
        _kernel._cache.flush()
        _kernel.recompile()


# ---------------------------------------------------------------------------------------
# Drake blocks
# ---------------------------------------------------------------------------------------


class MusculoskeletalGeometry(LeafSystem):
    r"""Joint state → MTU lengths, MTU velocities and moment arms (MODEL_SPEC §3.2).

    Stateless; every output is direct feedthrough from ``joint_state`` only.

    Input ports:
        ``joint_state`` (16): :math:`[q_8, \dot q_8]` [rad, rad/s], Geyer convention (§2.3).
    Output ports:
        ``mtu_length`` (22): :math:`l_{mtu}` [m], :func:`mtu_lengths`;
        ``mtu_velocity`` (22): :math:`\dot l_{mtu}` [m/s], :func:`mtu_velocities`;
        ``moment_arms`` (176): :math:`R` [m] (8 × 22, row-major, :math:`\tau = R F`),
        :func:`moment_arm_matrix`;
        ``geometry`` (220): the three above stacked, ``[l_mtu, v_mtu, R]`` in one compiled call
        (:func:`geometry_outputs`) -- the port the diagrams read, split by a C++ demultiplexer.
    """

    def __init__(self):
        super().__init__()
        self._joint_state = self.DeclareVectorInputPort("joint_state", 2 * N_JOINTS)
        deps = {self.input_port_ticket(self._joint_state.get_index())}
        self._mtu_length = self.DeclareVectorOutputPort(
            "mtu_length", N_MUSCLES, self._CalcMtuLength, prerequisites_of_calc=deps
        )
        self._mtu_velocity = self.DeclareVectorOutputPort(
            "mtu_velocity", N_MUSCLES, self._CalcMtuVelocity, prerequisites_of_calc=deps
        )
        self._moment_arms = self.DeclareVectorOutputPort(
            "moment_arms", N_JOINTS * N_MUSCLES, self._CalcMomentArms, prerequisites_of_calc=deps
        )
        self._geometry = self.DeclareVectorOutputPort(
            "geometry", GEOMETRY_SIZE, self._CalcGeometry, prerequisites_of_calc=deps
        )

    def _CalcGeometry(self, context, output):
        output.SetFromVector(geometry_outputs(self._joint_state.Eval(context)))

    def _CalcMtuLength(self, context, output):
        x = self._joint_state.Eval(context)
        output.SetFromVector(mtu_lengths(x[:N_JOINTS]))

    def _CalcMtuVelocity(self, context, output):
        x = self._joint_state.Eval(context)
        output.SetFromVector(mtu_velocities(x[:N_JOINTS], x[N_JOINTS:]))

    def _CalcMomentArms(self, context, output):
        x = self._joint_state.Eval(context)
        output.SetFromVector(moment_arm_matrix(x[:N_JOINTS]).ravel())


#: the stacked ``signals`` port of :class:`MuscleBank`, 22 each, in this order
SIGNALS = ("force", "force_length", "force_velocity", "fiber_velocity", "fiber_length")


@numba.njit(cache=True)
def _bank_signals(x, l_mtu):
    n = l_mtu.shape[0]
    F, f_l, f_v, v_ce = muscle_outputs(x[:n], x[n:], l_mtu)
    out = np.empty(5 * n)
    for i in range(n):
        out[i], out[n + i], out[2 * n + i], out[3 * n + i], out[4 * n + i] = F[i], f_l[i], f_v[i], v_ce[i], x[n + i]
    return out


@numba.njit(cache=True)
def _muscle_state_step(x, S, l_mtu, v_mtu, dt, n_sub):
    """:func:`muscle_step` on the bank's state vector ``[A, l_ce]`` (one compiled call per period)."""
    n = S.shape[0]
    A_next, l_next = muscle_step(x[:n], x[n:], S, l_mtu, v_mtu, dt, n_sub)
    out = np.empty(2 * n)
    for i in range(n):
        out[i] = A_next[i]
        out[n + i] = l_next[i]
    return out


class MuscleBank(LeafSystem):
    r"""The 22 Hill-type MTUs (Geyer & Herr 2010), MODEL_SPEC §3.3, as one discrete block.

    Discrete state (one group, 44): ``[A (22), l_ce (22)]`` [-, m], advanced every
    ``period`` by :func:`muscle_step` (exact activation, ``substeps`` SDIRK2 steps of the
    fibre length with the MTU length moving linearly inside the period). In the original
    model both are continuous states (§1.4) integrated by ode15s.

    Input ports:
        ``stimulation`` (22): :math:`S` [-], already clipped upstream (§4, §5);
        ``mtu_length`` (22): :math:`l_{mtu}` [m]; ``mtu_velocity`` (22): :math:`\dot l_{mtu}` [m/s].
    Output ports (functions of the state and ``mtu_length`` only, :func:`muscle_outputs`):
        ``force`` (22): :math:`F = F_{max} f_{se}` [N];
        ``fiber_length`` (22): :math:`l_{ce}` [m];
        ``fiber_velocity`` (22): :math:`v_{ce}` [m/s];
        ``force_length`` (22): :math:`f_l` [-];
        ``force_velocity`` (22): :math:`f_v` [-];
        ``activation`` (22): :math:`A` [-];
        ``signals`` (110): ``[force, force_length, force_velocity, fiber_velocity,
        fiber_length]`` (:data:`SIGNALS`) in one compiled call -- the port the diagrams read,
        split by a C++ demultiplexer.

    The algebraic outputs are computed once per context state in a cache entry shared by
    the single-signal output ports. ``stimulation`` and ``mtu_velocity`` are read only by the update,
    so they have no direct feedthrough.

    Args:
        period: update period [s] (the neural/muscle rate).
        substeps: SDIRK2 substeps per period, see :func:`muscle_step`.
        initial_activation: default A(0) (preA = 0.01, §2.9).

    The default state is the walking initial condition of §2.9: A = ``initial_activation``
    and the tendon exactly slack at the initial joint angles; use :meth:`set_initial_state`
    for another posture.
    """

    def __init__(
        self,
        period: float = 1e-3,
        substeps: int = DEFAULT_SUBSTEPS,
        initial_activation: float = _MC.pre_A,
    ):
        super().__init__()
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self._period = float(period)
        self._substeps = int(substeps)
        self._initial_activation = float(initial_activation)

        self._stimulation = self.DeclareVectorInputPort("stimulation", N_MUSCLES)
        self._mtu_length = self.DeclareVectorInputPort("mtu_length", N_MUSCLES)
        self._mtu_velocity = self.DeclareVectorInputPort("mtu_velocity", N_MUSCLES)

        l_mtu0 = mtu_lengths(_params.initial_joint_angles())
        self._state_index = self.DeclareDiscreteState(self._initial_state(l_mtu0, None))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._DoUpdate)

        self._outputs = self.DeclareCacheEntry(
            "muscle outputs [F, f_l, f_v, v_ce]",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros((4, N_MUSCLES))),
                calc=self._CalcMuscleOutputs,
            ),
            prerequisites_of_calc={
                self.xd_ticket(),
                self.input_port_ticket(self._mtu_length.get_index()),
            },
        )
        from_cache = {self._outputs.ticket()}
        from_state = {self.xd_ticket()}
        self._force = self.DeclareVectorOutputPort(
            "force", N_MUSCLES, self._CalcForce, prerequisites_of_calc=from_cache
        )
        self._fiber_length = self.DeclareVectorOutputPort(
            "fiber_length", N_MUSCLES, self._CalcFiberLength, prerequisites_of_calc=from_state
        )
        self._fiber_velocity = self.DeclareVectorOutputPort(
            "fiber_velocity", N_MUSCLES, self._CalcFiberVelocity, prerequisites_of_calc=from_cache
        )
        self._force_length = self.DeclareVectorOutputPort(
            "force_length", N_MUSCLES, self._CalcForceLength, prerequisites_of_calc=from_cache
        )
        self._force_velocity = self.DeclareVectorOutputPort(
            "force_velocity", N_MUSCLES, self._CalcForceVelocity, prerequisites_of_calc=from_cache
        )
        self._activation = self.DeclareVectorOutputPort(
            "activation", N_MUSCLES, self._CalcActivation, prerequisites_of_calc=from_state
        )
        self._signals = self.DeclareVectorOutputPort(
            "signals", len(SIGNALS) * N_MUSCLES, self._CalcSignals,
            prerequisites_of_calc={self.xd_ticket(), self.input_port_ticket(self._mtu_length.get_index())},
        )

        self._force_midpoint = self.DeclareVectorOutputPort(
            "force_midpoint", N_MUSCLES, self._CalcForceMidpoint,
            prerequisites_of_calc={self._outputs.ticket(), self.input_port_ticket(self._mtu_velocity.get_index())},
        )

    def _CalcForceMidpoint(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(force_midpoint(x[N_MUSCLES:], self._mtu_length.Eval(context), self._mtu_velocity.Eval(context),
                                            self._outputs.Eval(context)[3], self._period))

    def _CalcSignals(self, context, output):
        output.SetFromVector(_bank_signals(context.get_discrete_state(self._state_index).get_value(),
                                           self._mtu_length.Eval(context)))

    @property
    def period(self) -> float:
        return self._period

    @property
    def substeps(self) -> int:
        return self._substeps

    def _initial_state(self, l_mtu0, A0) -> np.ndarray:
        l_mtu0 = np.asarray(l_mtu0, dtype=float).reshape(N_MUSCLES)
        A = np.broadcast_to(self._initial_activation if A0 is None else A0, (N_MUSCLES,))
        return np.concatenate([A, l_mtu0 - L_SLACK])

    def set_initial_state(self, context, l_mtu0, A0=None) -> None:
        r"""Set A and l_ce in ``context`` with the tendon exactly slack (MODEL_SPEC §2.9).

        .. math::
            l_{ce} = l_{mtu,0} - l_{slack}
            \;\Rightarrow\; F = 0,\; f_v = 0,\; v_{ce} = -v_{max}; \qquad A = A_0

        Args:
            context: this system's context (or its subcontext in a diagram).
            l_mtu0: MTU lengths [m] (22), e.g. ``mtu_lengths(q0)``.
            A0: activation, scalar or 22-vector; default ``initial_activation`` (0.01).
        """
        context.SetDiscreteState(self._state_index, self._initial_state(l_mtu0, A0))

    def _DoUpdate(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            _muscle_state_step(
                context.get_discrete_state(self._state_index).get_value(),
                self._stimulation.Eval(context),
                self._mtu_length.Eval(context),
                self._mtu_velocity.Eval(context),
                self._period,
                self._substeps,
            )
        )

    def _CalcMuscleOutputs(self, context, value):
        x = context.get_discrete_state(self._state_index).value()
        F, f_l, f_v, v_ce = muscle_outputs(
            x[:N_MUSCLES], x[N_MUSCLES:], self._mtu_length.Eval(context)
        )
        out = value.get_mutable_value()
        out[0] = F
        out[1] = f_l
        out[2] = f_v
        out[3] = v_ce

    def _CalcForce(self, context, output):
        output.SetFromVector(self._outputs.Eval(context)[0])

    def _CalcForceLength(self, context, output):
        output.SetFromVector(self._outputs.Eval(context)[1])

    def _CalcForceVelocity(self, context, output):
        output.SetFromVector(self._outputs.Eval(context)[2])

    def _CalcFiberVelocity(self, context, output):
        output.SetFromVector(self._outputs.Eval(context)[3])

    def _CalcFiberLength(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state_index).value()[N_MUSCLES:])

    def _CalcActivation(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state_index).value()[:N_MUSCLES])


def force_midpoint(l_ce, l_mtu, v_mtu, v_ce, period):
    r"""The MTU force half a period ahead, to first order: the mean over the coming period of the
    continuous force, which a zero-order hold of :math:`F(t_k)` lags by h/2.

    .. math:: F(t_k + h/2) \approx F + \tfrac{h}{2}\,\dot F,\qquad
              \dot F = F_{max}\,\frac{d f_{se}}{d l_{se}}\,(v_{mtu} - v_{ce})
              = F_{max}\,\frac{2\,\varepsilon}{\varepsilon_{ref}^2\, l_{slack}}\,(v_{mtu} - v_{ce})
              \quad (\varepsilon = l_{se}/l_{slack} - 1 > 0)

    (the state's own derivative; it needs no stimulation, so no algebraic loop through the plant).
    """
    strain = (np.asarray(l_mtu) - np.asarray(l_ce)) / L_SLACK - 1.0
    e = np.maximum(strain, 0.0) / EPS_REF
    F = F_MAX * e * e
    dF = F_MAX * 2.0 * e / (EPS_REF * L_SLACK) * (np.asarray(v_mtu) - np.asarray(v_ce))
    return np.maximum(F + 0.5 * period * dF, 0.0)


def activation_midpoint_weight(period: float, tau: float = None) -> float:
    """Weight ``m`` of :class:`StimulationMidpoint`: ``c/(1 − a)`` of the first-order hold of the
    activation ODE (τ_A = 10 ms: 0.508 at h = 1 ms, → 1/2 as h → 0)."""
    tau = TAU_ACT if tau is None else tau
    a = np.exp(-period / tau)
    return (1.0 - (tau / period) * (1.0 - a)) / (1.0 - a)


class StimulationMidpoint(LeafSystem):
    r"""The stimulation the muscles hold over the coming period, extrapolated to its middle
    (not in the walking model; ``activation_hold: midpoint`` of the fixed trunk).

    The muscle bank integrates :math:`\dot A = (S - A)/\tau_A` exactly for S *held* over the
    period at its sampled value, which lags a continuous S(t) by h/2. For S moving linearly the
    exact first-order-hold step is :math:`A_{k+1} = a A_k + (1-a) S_k + c (S_{k+1} - S_k)`;
    with the slope taken from the last period (S_{k+1} is not known yet) this is the held value

    .. math:: S_{held} = \mathrm{clip}\big(S_k + m\,(S_k - S_{k-1}),\; 0.001,\; 1\big),
              \qquad m = \frac{c}{1-a} \approx \tfrac12

    Input ``stimulation`` (22), output ``stimulation`` (22, direct feedthrough); discrete
    state S_{k-1} (22), set to S(0) by :meth:`set_initial_state`.
    """

    def __init__(self, period: float = 1e-3, s_min: float = 0.001, s_max: float = 1.0):
        super().__init__()
        self.period = float(period)
        self.weight = activation_midpoint_weight(self.period)
        self._lo, self._hi = float(s_min), float(s_max)
        self._in = self.DeclareVectorInputPort("stimulation", N_MUSCLES)
        self._state = self.DeclareDiscreteState(N_MUSCLES)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        self.DeclareVectorOutputPort("stimulation", N_MUSCLES, self._CalcOutput,
                                     prerequisites_of_calc={self.xd_ticket(), self._in.ticket()})

    def set_initial_state(self, context, S0) -> None:
        context.SetDiscreteState(self._state, np.broadcast_to(np.asarray(S0, float), (N_MUSCLES,)).copy())

    def held(self, S, S_prev) -> np.ndarray:
        S = np.asarray(S, float)
        return np.clip(S + self.weight * (S - np.asarray(S_prev, float)), self._lo, self._hi)

    def _CalcOutput(self, context, output):
        output.SetFromVector(self.held(self._in.Eval(context), context.get_discrete_state(self._state).get_value()))

    def _DoUpdate(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._state).SetFromVector(self._in.Eval(context))


class MuscleTorques(LeafSystem):
    r"""Joint torques of the muscles, :math:`\tau = R F` (MODEL_SPEC §2.4, §3.2).

    Input ports:
        ``moment_arms`` (176): :math:`R` [m], 8 × 22 row-major (:class:`MusculoskeletalGeometry`);
        ``force`` (22): :math:`F` [N] (:class:`MuscleBank`).
    Output ports:
        ``joint_torque`` (8): :math:`\tau` [N·m], Geyer convention (positive extends the hip
        and knee, abducts the hip, plantarflexes the ankle). Soft joint limits (§2.5) are
        added elsewhere.
    """

    def __init__(self):
        super().__init__()
        self._moment_arms = self.DeclareVectorInputPort("moment_arms", N_JOINTS * N_MUSCLES)
        self._force = self.DeclareVectorInputPort("force", N_MUSCLES)
        self._joint_torque = self.DeclareVectorOutputPort(
            "joint_torque",
            N_JOINTS,
            self._CalcJointTorque,
            prerequisites_of_calc={
                self.input_port_ticket(self._moment_arms.get_index()),
                self.input_port_ticket(self._force.get_index()),
            },
        )

    def _CalcJointTorque(self, context, output):
        output.SetFromVector(_torque_of(self._moment_arms.Eval(context), self._force.Eval(context)))


@numba.njit(cache=True)
def _torque_of(R_flat, F):
    """τ = R F with R given row-major (8 × 22) as the ``moment_arms`` port carries it."""
    nm = F.shape[0]
    nj = R_flat.shape[0] // nm
    tau = np.zeros(nj)
    for i in range(nj):
        s = 0.0
        for k in range(nm):
            s += R_flat[i * nm + k] * F[k]
        tau[i] = s
    return tau
