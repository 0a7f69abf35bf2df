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


# ----------------------------------------------------------------------------------------
# Compiled kernel (same formulas, scalar code): what the Vestibular block calls every period.
# tests/test_walking_blocks.py checks it against the readable functions above.
# ----------------------------------------------------------------------------------------
from numba import njit  # noqa: E402


@njit(cache=True)
def raw_sensors(p_T, v_T, w_T, R_MT, p_HL, p_HR, p_AL, p_AR):
    """``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat, p_T(3), v_T(3), ω_T(3), EulerXYZ(3)]`` (23)."""
    out = np.empty(23)
    dx, dz = p_HR[0] - p_HL[0], p_HR[2] - p_HL[2]
    nrm = np.sqrt(dx * dx + dz * dz)
    zx, zz = dx / nrm, dz / nrm
    # x_h = y × z_h = (z_z, 0, −z_x); rows of R_h: x_h, y, z_h
    xx, xz = zz, -zx

    def h(v0, v1, v2):
        return xx * v0 + xz * v2, v1, zx * v0 + zz * v2

    for k, pA in enumerate((p_AL, p_AR)):
        a, b, c = h(p_T[0] - pA[0], p_T[1] - pA[1], p_T[2] - pA[2])
        out[3 * k], out[3 * k + 1], out[3 * k + 2] = a, b, c
    out[6], out[7], out[8] = h(v_T[0], v_T[1], v_T[2])
    # pitch: n = R_h (p_T − mid-hip), n_z := 0
    n0, n1, _ = h(p_T[0] - 0.5 * (p_HL[0] + p_HR[0]), p_T[1] - 0.5 * (p_HL[1] + p_HR[1]), p_T[2] - 0.5 * (p_HL[2] + p_HR[2]))
    nn = np.sqrt(n0 * n0 + n1 * n1)
    ny = min(max(n1 / nn, -1.0), 1.0)
    out[9] = -(1.0 if n0 >= 0.0 else -1.0) * np.arccos(ny)
    m0, m1, m2 = h(p_HR[0] - p_HL[0], p_HR[1] - p_HL[1], p_HR[2] - p_HL[2])
    mm = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    mz = min(max(m2 / mm, -1.0), 1.0)
    out[10] = -(1.0 if m1 / mm >= 0.0 else -1.0) * np.arccos(mz)
    for i in range(3):
        out[11 + i] = p_T[i]
        out[14 + i] = v_T[i]
        out[17 + i] = w_T[i]
    out[20] = np.arctan2(-R_MT[1, 2], R_MT[2, 2])
    out[21] = np.arcsin(min(max(R_MT[0, 2], -1.0), 1.0))
    out[22] = np.arctan2(-R_MT[0, 1], R_MT[0, 0])
    return out


@njit(cache=True)
def sphere_heights_kernel(R_WF_left, p_WF_left, R_WF_right, p_WF_right, points, ground):
    """2×4 sphere-centre heights (Drake world z = model y) of the foot points ``points`` (3×4, foot frame)."""
    out = np.empty((2, 4))
    for i in range(2):
        R = R_WF_left if i == 0 else R_WF_right
        p = p_WF_left if i == 0 else p_WF_right
        for k in range(4):
            out[i, k] = R[2, 0] * points[0, k] + R[2, 1] * points[1, k] + R[2, 2] * points[2, k] + p[2] - ground
    return out


# ----------------------------------------------------------------------------------------
# Compiled forward kinematics of the floating walker (what Vestibular and ContactSensor read)
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def _axis_rotation(axis, q):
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
def _quaternion_rotation(w, x, y, z):
    """Rotation matrix of a (not necessarily unit) quaternion, as Drake's RotationMatrix(q)."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    return R


@njit(cache=True)
def _mat3(A, B, out):
    """out = A B for 3×3 (explicit loops: numba's ``@`` calls BLAS, slow at this size)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _affine3(p, R, v, out):
    """out = p + R v for 3-vectors."""
    for i in range(3):
        out[i] = p[i] + R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]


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
    R[0] = _quaternion_rotation(x[iq], x[iq + 1], x[iq + 2], x[iq + 3])
    p[0, 0], p[0, 1], p[0, 2] = x[iq + 4], x[iq + 5], x[iq + 6]
    R_WF = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    p_WF = np.empty(3)
    for leg in range(2):
        parent = 0
        for j in range(4):
            k = 4 * leg + j
            b = 1 + k
            _mat3(R[parent], R_PF[k], R_WF)
            _affine3(p[parent], R[parent], p_PF[k], p_WF)
            _mat3(R_WF, _axis_rotation(axes[k], x[q_index[k]]), R_WM)
            _mat3(R_WM, R_MB[k], R[b])
            _affine3(p_WF, R_WM, p_MB[k], p[b])
            parent = b
    w_T = np.empty(3)
    v_T = np.empty(3)
    for i in range(3):
        w_T[i] = x[iv + i]
        v_T[i] = x[iv + 3 + i]
    return R, p, v_T, w_T


@njit(cache=True)
def _vec3(R, v):
    out = np.empty(3)
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]
    return out


#: rows of :func:`chain_kinematics` for [left, right] thigh (hip centre) and foot (ankle centre)
THIGH_ROWS, FOOT_ROWS = (2, 6), (4, 8)


@njit(cache=True)
def vestibular_kernel(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB, R_MW):
    """:func:`raw_sensors` of plant state ``x`` (compiled kinematics, model axes ``R_MW``)."""
    R, p, v, w = chain_kinematics(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)
    R_MT = np.empty((3, 3))
    _mat3(R_MW, R[0], R_MT)
    (hl, hr), (al, ar) = THIGH_ROWS, FOOT_ROWS
    return raw_sensors(_vec3(R_MW, p[0]), _vec3(R_MW, v), _vec3(R_MW, w), R_MT, _vec3(R_MW, p[hl]), _vec3(R_MW, p[hr]),
                       _vec3(R_MW, p[al]), _vec3(R_MW, p[ar]))


@njit(cache=True)
def foot_sphere_heights(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB, points, ground):
    """:func:`sphere_heights_kernel` of plant state ``x`` (compiled kinematics)."""
    R, p, _, _ = chain_kinematics(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)
    al, ar = FOOT_ROWS
    return sphere_heights_kernel(R[al], p[al], R[ar], p[ar], points, ground)


@njit(cache=True)
def contact_flags_of(heights, radius):
    """[left, right] ∈ {0, 1} from the 2×4 sphere-centre heights: any sphere centre of the foot
    lower than ``radius`` (§2.7)."""
    out = np.zeros(2)
    for i in range(2):
        for k in range(heights.shape[1]):
            if heights[i, k] < radius:
                out[i] = 1.0
    return out
