"""Closed-form leg kinematics in the trunk frame (MODEL_SPEC §2.3). Pure numpy.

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

from .params import raw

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
