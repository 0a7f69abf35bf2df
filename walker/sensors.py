"""Sensor formulas of MODEL_SPEC §2.10 ("Vestibular System") as pure functions.

All positions and velocities are in the MODEL world (y up, x forward, z right; §2.1),
metres and m/s; angles in rad. The blocks that filter and delay these signals
(Vestibular, Proprioception) build on these kernels.
"""
from __future__ import annotations

import numpy as np

_Y = np.array([0.0, 1.0, 0.0])


def _sgn(x: float) -> float:
    """Sign with sgn(0) = +1 (MODEL_SPEC §2.10)."""
    return 1.0 if x >= 0.0 else -1.0


def heading_frame(p_HL, p_HR) -> np.ndarray:
    r"""Heading-frame rotation ``R_h`` (3×3) from the hip positions (MODEL_SPEC §2.10).

    .. math::
        z_h = \frac{[1,0,1]\odot(p_{HR}-p_{HL})}{\lVert\cdot\rVert},\quad y = [0,1,0],\quad
        x_h = y \times z_h,\qquad R_h = [x_h; y; z_h]\ \text{(rows)}

    ``R_h @ w`` gives a world vector in (forward, up, right) heading coordinates.
    """
    d = np.asarray(p_HR, dtype=float) - np.asarray(p_HL, dtype=float)
    z_h = np.array([d[0], 0.0, d[2]])
    z_h /= np.linalg.norm(z_h)
    x_h = np.cross(_Y, z_h)
    return np.vstack([x_h, _Y, z_h])


def com_to_ankle(R_h, p_T, p_A) -> np.ndarray:
    """``d_X = R_h (p_T − p_AX)``: trunk COM relative to ankle joint X, heading frame [m]."""
    return np.asarray(R_h) @ (np.asarray(p_T, dtype=float) - np.asarray(p_A, dtype=float))


def trunk_pitch_roll(R_h, p_T, p_HL, p_HR) -> tuple[float, float]:
    """Trunk pitch ``TrunkRot_sag`` and roll ``TrunkRot_lat`` [rad] (MODEL_SPEC §2.10).

    * pitch: ``n = R_h p_T − ½(R_h p_HL + R_h p_HR)`` with ``n_z := 0``, normalised;
      ``TrunkRot_sag = −sgn(n_x) acos(n_y)`` -- negative = forward lean;
    * roll: ``n = normalize(R_h (p_HR − p_HL))``; ``TrunkRot_lat = −sgn(n_y) acos(n_z)``
      -- positive = right hip lower.
    """
    R_h = np.asarray(R_h)
    p_HL = np.asarray(p_HL, dtype=float)
    p_HR = np.asarray(p_HR, dtype=float)
    n = R_h @ np.asarray(p_T, dtype=float) - 0.5 * (R_h @ p_HL + R_h @ p_HR)
    n[2] = 0.0
    n /= np.linalg.norm(n)
    sag = -_sgn(n[0]) * np.arccos(np.clip(n[1], -1.0, 1.0))
    m = R_h @ (p_HR - p_HL)
    m /= np.linalg.norm(m)
    lat = -_sgn(m[1]) * np.arccos(np.clip(m[2], -1.0, 1.0))
    return float(sag), float(lat)


def euler_xyz_intrinsic(R) -> np.ndarray:
    """Intrinsic X-Y-Z Euler angles ``[a, b, c]`` of ``R = Rx(a) Ry(b) Rz(c)`` [rad]
    (the trunk-sensor angles of MODEL_SPEC §2.10; ``R`` = trunk orientation in model axes)."""
    R = np.asarray(R, dtype=float)
    b = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([a, b, c])


def body_frame_sensors(p_T, v_T, p_HL, p_HR, p_AL, p_AR) -> np.ndarray:
    """The first 11 raw body-frame signals of MODEL_SPEC §2.10:
    ``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat]`` (before the rate filters and
    the LPF_0.01; the 13-vector appends the two DER_0.015 rates)."""
    R_h = heading_frame(p_HL, p_HR)
    sag, lat = trunk_pitch_roll(R_h, p_T, p_HL, p_HR)
    return np.concatenate(
        [
            com_to_ankle(R_h, p_T, p_AL),
            com_to_ankle(R_h, p_T, p_AR),
            R_h @ np.asarray(v_T, dtype=float),
            [sag, lat],
        ]
    )
