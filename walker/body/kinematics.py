"""Leg kinematics (MODEL_SPEC §2.3): the closed forms in the trunk frame and the compiled chain.

Two parts, each written once for the package:

* closed-form planar-plus-roll leg kinematics in the trunk frame (pure numpy, reaching
  targets and metrics): :func:`ankle_position`, :func:`ankle_positions`, :func:`leg_ik`;
* compiled (numba) forward kinematics of the floating walker, read every period by the
  vestibular and contact sensors (:func:`chain_kinematics`), and the 3-vector / 3×3 helpers
  that it and the internal model's Newton–Euler pass
  (:func:`walker.supraspinal.internal_model.leg_inverse_dynamics`) share.

Closed forms
------------

Model axes: x forward, y up, z right. With the trunk upright, a leg with joint angles
``(qHP, qHR, qK, qA)`` (Geyer convention) has

.. math::

    R_{trunk,thigh} = R_z(\\pi - q_{HP})\\,R_x(s\\,q_{HR}),\\quad
    R_{thigh,shank} = R_z(\\pi + q_K),\\quad R_{shank,foot} = R_z(\\pi/2 - q_A)

with ``s = +1`` (left) / ``−1`` (right), the hip at ``[0, −0.35, ∓0.10]`` from the
trunk COM and 0.46 m thigh and shank. :func:`ankle_position` and :func:`leg_ik`
are exact inverses on the flexed-knee branch (``qK ≤ π``). Drake's forward
kinematics of ``sdf/walker.sdf`` is checked against these formulas in the tests.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..model.params import raw

_B = raw()["body"]
HIP = {"left": np.array(_B["trunk"]["hip_left_in_frame_m"], float), "right": np.array(_B["trunk"]["hip_right_in_frame_m"], float)}
L_THIGH = -float(_B["thigh"]["knee_in_frame_m"][1])
L_SHANK = -float(_B["shank"]["ankle_in_frame_m"][1])
SIDE_SIGN = {"left": 1.0, "right": -1.0}


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ankle_position(q4, side: str = "left") -> np.ndarray:
    """Ankle-joint position relative to the trunk COM, trunk frame (upright trunk) [m]."""
    qhp, qhr, qk = q4[0], q4[1], q4[2]
    R_th = _rz(np.pi - qhp) @ _rx(SIDE_SIGN[side] * qhr)
    knee = np.array([0.0, -L_THIGH, 0.0])
    ankle_in_thigh = knee + _rz(np.pi + qk) @ np.array([0.0, -L_SHANK, 0.0])
    return HIP[side] + R_th @ ankle_in_thigh


def ankle_positions(q, side: str = "left") -> np.ndarray:
    """Vectorised :func:`ankle_position` for ``q`` of shape (n, 4): returns (n, 3)."""
    q = np.atleast_2d(q)
    qhp, qhr, qk = q[:, 0], q[:, 1], q[:, 2]
    # ankle in thigh frame: [-l sin qK, -l_t + l cos qK, 0]
    ax = -L_SHANK * np.sin(qk)
    ay = -L_THIGH + L_SHANK * np.cos(qk)
    phi = SIDE_SIGN[side] * qhr
    # Rx(phi) [ax, ay, 0] = [ax, ay cos phi, ay sin phi]; then Rz(beta), beta = pi - qHP
    y1, z1 = ay * np.cos(phi), ay * np.sin(phi)
    beta = np.pi - qhp
    x = np.cos(beta) * ax - np.sin(beta) * y1
    y = np.sin(beta) * ax + np.cos(beta) * y1
    return HIP[side] + np.stack([x, y, z1], axis=1)


def leg_ik(p_ankle, side: str = "left") -> np.ndarray:
    """Hip pitch, hip roll and knee (rad) that put the ankle at ``p_ankle`` (trunk frame).

    Closed form on the flexed-knee branch ``qK ∈ (0, π]`` with ``cos(hip roll) > 0``.
    Raises ``ValueError`` when the point is out of reach.
    """
    d = np.asarray(p_ankle, float) - HIP[side]
    r2 = float(d @ d)
    if not (abs(L_THIGH - L_SHANK) ** 2 <= r2 <= (L_THIGH + L_SHANK) ** 2 + 1e-12):
        raise ValueError(f"ankle target {tuple(np.round(p_ankle, 4))} m is out of reach of the {side} leg (|d| = {np.sqrt(r2):.3f} m)")
    cos_k = (r2 - L_THIGH**2 - L_SHANK**2) / (2 * L_THIGH * L_SHANK)
    # |a_t|^2 = l_t^2 + l_s^2 - 2 l_t l_s cos(qK)  ->  with the sign of the model: a_t = [-l sin qK, -l_t + l cos qK]
    qk = np.arccos(np.clip(-cos_k, -1.0, 1.0))
    ax = -L_SHANK * np.sin(qk)
    ay = -L_THIGH + L_SHANK * np.cos(qk)
    sin_phi = d[2] / ay
    if abs(sin_phi) > 1:
        raise ValueError(f"ankle target {tuple(np.round(p_ankle, 4))} m needs |hip roll| > 90 deg")
    phi = np.arcsin(sin_phi)
    y1 = ay * np.cos(phi)
    beta = np.arctan2(d[1], d[0]) - np.arctan2(y1, ax)
    qhp = np.pi - beta
    qhp = (qhp + np.pi) % (2 * np.pi) - np.pi if qhp > 2 * np.pi else qhp
    return np.array([qhp % (2 * np.pi), phi / SIDE_SIGN[side], qk])


# ----------------------------------------------------------------------------------------
# Compiled forward kinematics of the floating walker (what Vestibular and ContactSensor read)
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def axis_rotation(axis, q):
    """Rotation by ``q`` [rad] about the unit ``axis`` (Rodrigues)."""
    c, s = np.cos(q), np.sin(q)
    x, y, z = axis[0], axis[1], axis[2]
    C = 1.0 - c
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    return R


@njit(cache=True)
def quaternion_rotation(w, x, y, z):
    """Rotation matrix of a (not necessarily unit) quaternion, as Drake's RotationMatrix(q)."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    return R


@njit(cache=True)
def mat3_into(A, B, out):
    """out = A B for 3×3 (explicit loops: numba's ``@`` calls BLAS, slow at this size)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def affine3_into(p, R, v, out):
    """out = p + R v for 3-vectors."""
    for i in range(3):
        out[i] = p[i] + R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]


@njit(cache=True)
def joint_rotations_into(R_P, R_PF, axis, q, R_MB, R_WF, R_WM, R_WB):
    """World orientations across one revolute joint of the chain (the step :func:`chain_kinematics`
    and the internal model's Newton–Euler pass share): the joint frame ``R_WF = R_P R_PF``, its
    rotated child frame ``R_WM = R_WF R_axis(q)`` and the child body ``R_WB = R_WM R_MB``
    (``R_P``: the parent body's world orientation; outputs written in place).

    Only the orientations: the two callers form the positions ``p + R v`` with the terms summed
    in different orders (``affine3_into`` here, ``add3(p, mat_vec(R, v))`` in the Newton–Euler
    pass), which round differently in the last bit, so each keeps its own to leave every
    trajectory bit-identical."""
    mat3_into(R_P, R_PF, R_WF)
    mat3_into(R_WF, axis_rotation(axis, q), R_WM)
    mat3_into(R_WM, R_MB, R_WB)


@njit(cache=True)
def chain_kinematics(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB):
    """World poses of the trunk and of the 8 leg bodies from a floating walker's plant state.

    Args:
        x: plant state (nq + nv); ``iq``: index in ``x`` of the trunk's quaternion floating
            joint positions [qw, qx, qy, qz, px, py, pz]; ``iv``: index in ``x`` of its
            velocities [ω_W, v_W].
        q_index: (8,) joint-angle slots, order [L HP, L HR, L K, L A, R HP, R HR, R K, R A];
            each leg is a serial chain trunk → hip → thigh → shank → foot.
        R_PF, p_PF: (8, 3, 3), (8, 3) joint frame F in the parent body; ``axes`` (8, 3) the
            revolute axis in F; R_MB, p_MB: the child body frame B in the joint's child frame M.

    Returns:
        ``(R, p, v_T, w_T)``: (9, 3, 3) and (9, 3) world poses of [trunk, then per leg hip,
        thigh, shank, foot], the trunk's translational and angular velocity (Drake world).
    """
    R = np.empty((9, 3, 3))
    p = np.empty((9, 3))
    R_T = quaternion_rotation(x[iq], x[iq + 1], x[iq + 2], x[iq + 3])
    for i in range(3):
        for j in range(3):
            R[0, i, j] = R_T[i, j]
    p[0, 0], p[0, 1], p[0, 2] = x[iq + 4], x[iq + 5], x[iq + 6]
    R_WF = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    p_WF = np.empty(3)
    for leg in range(2):
        parent = 0
        for j in range(4):
            k = 4 * leg + j
            b = 1 + k
            joint_rotations_into(R[parent], R_PF[k], axes[k], x[q_index[k]], R_MB[k], R_WF, R_WM, R[b])
            affine3_into(p[parent], R[parent], p_PF[k], p_WF)
            affine3_into(p_WF, R_WM, p_MB[k], p[b])
            parent = b
    w_T = np.empty(3)
    v_T = np.empty(3)
    for i in range(3):
        w_T[i] = x[iv + i]
        v_T[i] = x[iv + 3 + i]
    return R, p, v_T, w_T


# 3-vectors as tuples (they stay in registers: no allocation)
@njit(cache=True)
def cross3(a, b):
    """Cross product of 3-tuples (tuples stay in registers: no allocation)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def add3(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True)
def sub3(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def scale3(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@njit(cache=True)
def mat_vec(R, v):
    return (R[0, 0] * v[0] + R[0, 1] * v[1] + R[0, 2] * v[2], R[1, 0] * v[0] + R[1, 1] * v[1] + R[1, 2] * v[2],
            R[2, 0] * v[0] + R[2, 1] * v[1] + R[2, 2] * v[2])


@njit(cache=True)
def mat_t_vec(R, v):
    """Rᵀ v."""
    return (R[0, 0] * v[0] + R[1, 0] * v[1] + R[2, 0] * v[2], R[0, 1] * v[0] + R[1, 1] * v[1] + R[2, 1] * v[2],
            R[0, 2] * v[0] + R[1, 2] * v[1] + R[2, 2] * v[2])


#: rows of :func:`chain_kinematics` for [left, right] thigh (hip centre) and foot (ankle centre)
THIGH_ROWS, FOOT_ROWS = (2, 6), (4, 8)
