"""The supraspinal internal model (MODEL_SPEC §6.5–6.7).

Blocks (each a Drake ``LeafSystem``, mirroring the Simulink subsystems of §1.1; the planner
of §6.4 is :mod:`walker.supraspinal.planner`):

* :class:`InverseDynamics`     — "Inverse Dynamics" (§6.5): joint torques for the
  desired accelerations on a separate controller plant parsed from the same SDF;
* :class:`ForceDistribution`   — "torques --> forces" (§6.6): iterative positive
  pseudo-inverse of the moment-arm matrix (as built: 6 applications; the paper's 7
  and non-negative least squares are options);
* :class:`InverseMuscleModel`  — "Inversion of Muscle Model" + "Stretch Reflex
  Inversion" (§6.7): stimulation S̃ and descending command u.

:func:`add_internal_model` wires the last three into a builder.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.math import RotationMatrix
from pydrake.multibody.tree import JointIndex, MultibodyForces
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..body.kinematics import (add3, cross3, joint_rotations_into, mat3_into, mat_t_vec, mat_vec, quaternion_rotation,
                               scale3, sub3)
from ..body.plant import chain_constants
from ..model.params import MUSCLE_NAMES, N_JOINTS, N_JOINTS_LEG, N_MUSCLES, N_MUSCLES_LEG, muscle_constants, raw


@njit(cache=True)
def _base_state_into(x, base12, R_WM, iq, iv):
    """Write the floating trunk's quaternion, position, ω and v (Drake world) into ``x``.

    ``base12`` (model axes): position, linear velocity, angular velocity, intrinsic X-Y-Z Euler
    angles (R_MB = Rx(a) Ry(b) Rz(c)).
    """
    a, b, c = base12[9], base12[10], base12[11]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    R_MB = np.empty((3, 3))  # (element-wise, not np.array of nested lists: quicker to compile)
    R_MB[0, 0], R_MB[0, 1], R_MB[0, 2] = cb * cc, -cb * sc, sb
    R_MB[1, 0], R_MB[1, 1], R_MB[1, 2] = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    R_MB[2, 0], R_MB[2, 1], R_MB[2, 2] = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    R = np.empty((3, 3))
    mat3_into(R_WM, R_MB, R)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        w, qx, qy, qz = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, qx, qy, qz = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, qx, qy, qz = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, qx, qy, qz = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    x[iq], x[iq + 1], x[iq + 2], x[iq + 3] = w, qx, qy, qz
    # 3-tuples, not slices of base12: one compiled mat_vec for tuples whatever base12's flags (numba
    # compiles a callee once per argument type, readonly and writable arrays apart)
    p = mat_vec(R_WM, (base12[0], base12[1], base12[2]))
    v = mat_vec(R_WM, (base12[3], base12[4], base12[5]))
    om = mat_vec(R_WM, (base12[6], base12[7], base12[8]))
    for i in range(3):
        x[iq + 4 + i] = p[i]
        x[iv + i] = om[i]
        x[iv + 3 + i] = v[i]


@njit(cache=True)
def _scatter_joints(x, vdot, joint_state, qdd8, qi, xvi, vi):
    """x[qi] = q, x[xvi] = q̇, vdot[vi] = q̈ (in place)."""
    n = qi.shape[0]
    for k in range(n):
        x[qi[k]] = joint_state[k]
        x[xvi[k]] = joint_state[n + k]
        vdot[vi[k]] = qdd8[k]


@njit(cache=True)
def _gather(v, idx):
    out = np.empty(idx.shape[0])
    for k in range(idx.shape[0]):
        out[k] = v[idx[k]]
    return out


@njit(cache=True)
def leg_inverse_dynamics(x, qdd8, iq, iv, q_index, qd_index, R_PF, p_PF, axes, R_MB, p_MB, mass, com_B, I_com_B, a_trunk):
    """Joint torques of the 8 leg joints by recursive Newton–Euler (compiled), the trunk's
    motion prescribed: its pose and velocity from ``x`` and its acceleration ``a_trunk``
    (translational, world; angular 0). With ``a_trunk = −g`` this is the inverse dynamics
    in gravity (uniform field ≡ accelerated base). Same conventions as
    :func:`walker.body.kinematics.chain_kinematics`; per leg body (hip, thigh, shank, foot, order of
    the joints): ``mass`` (8), ``com_B`` (8, 3) and the rotational inertia about the COM
    ``I_com_B`` (8, 3, 3), body frame. ``qd_index``: joint-rate slots in ``x``.
    Equals Drake's ``CalcInverseDynamics`` on the same plant (tests/test_internal_model.py).
    """
    R0 = quaternion_rotation(x[iq], x[iq + 1], x[iq + 2], x[iq + 3])
    tau = np.zeros(8)
    R_WF = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    Rs = np.empty((5, 3, 3))
    pF = np.empty((4, 3))
    pc = np.empty((4, 3))
    aW = np.empty((4, 3))
    f = np.empty((4, 3))
    n = np.empty((4, 3))
    for leg in range(2):
        for i in range(3):
            for j in range(3):
                Rs[0, i, j] = R0[i, j]
        pp = (x[iq + 4], x[iq + 5], x[iq + 6])
        wp = (x[iv], x[iv + 1], x[iv + 2])
        alp = (0.0, 0.0, 0.0)
        ap = (a_trunk[0], a_trunk[1], a_trunk[2])
        for j in range(4):
            k = 4 * leg + j
            Rp = Rs[j]
            # the chain's forward pass (orientations shared with chain_kinematics; positions in this
            # pass's own summation order, see joint_rotations_into)
            joint_rotations_into(Rp, R_PF[k], axes[k], x[q_index[k]], R_MB[k], R_WF, R_WM, Rs[j + 1])
            p_F = add3(pp, mat_vec(Rp, p_PF[k]))
            a = mat_vec(R_WF, axes[k])
            qd, qdd = x[qd_index[k]], qdd8[k]
            w = add3(wp, scale3(a, qd))
            al = add3(add3(alp, cross3(wp, scale3(a, qd))), scale3(a, qdd))
            R = Rs[j + 1]
            p = add3(p_F, mat_vec(R_WM, p_MB[k]))
            r1 = sub3(p_F, pp)
            r2 = sub3(p, p_F)
            acc = add3(add3(add3(ap, cross3(alp, r1)), add3(cross3(wp, cross3(wp, r1)), cross3(al, r2))), cross3(w, cross3(w, r2)))
            c = mat_vec(R, com_B[k])
            a_c = add3(add3(acc, cross3(al, c)), cross3(w, cross3(w, c)))
            # n = I_W α + ω × I_W ω with I_W = R I_B Rᵀ, applied as R (I_B (Rᵀ v))
            Ial = mat_vec(R, mat_vec(I_com_B[k], mat_t_vec(R, al)))
            Iw = mat_vec(R, mat_vec(I_com_B[k], mat_t_vec(R, w)))
            nn = add3(Ial, cross3(w, Iw))
            m = mass[k]
            for i in range(3):
                f[j, i] = m * a_c[i]
                n[j, i] = nn[i]
                pF[j, i] = p_F[i]
                pc[j, i] = p[i] + c[i]
                aW[j, i] = a[i]
            pp, wp, alp, ap = p, w, al, acc
        Fc = (0.0, 0.0, 0.0)
        Nc = (0.0, 0.0, 0.0)
        for j in range(3, -1, -1):
            fj = (f[j, 0], f[j, 1], f[j, 2])
            Nj = add3(add3((n[j, 0], n[j, 1], n[j, 2]), cross3(sub3((pc[j, 0], pc[j, 1], pc[j, 2]), (pF[j, 0], pF[j, 1], pF[j, 2])), fj)), Nc)
            if j < 3:
                Nj = add3(Nj, cross3((pF[j + 1, 0] - pF[j, 0], pF[j + 1, 1] - pF[j, 1], pF[j + 1, 2] - pF[j, 2]), Fc))
            tau[4 * leg + j] = aW[j, 0] * Nj[0] + aW[j, 1] * Nj[1] + aW[j, 2] * Nj[2]
            Fc, Nc = add3(fj, Fc), Nj
    return tau


class InverseDynamics(LeafSystem):
    """Joint torques that realise the desired accelerations (MODEL_SPEC §6.5, paper eq. 11).

    .. math:: \\tilde\\tau = M(\\hat q)\\,\\ddot{\\tilde q} + C(\\hat q, \\hat{\\dot q}) + G(\\hat q)

    evaluated on ``controller_plant``, a separate floating-base plant parsed from the
    same SDF, with the trunk (base) acceleration set to zero and no external forces
    (the internal model knows nothing of ground contact). Gravity enters as an upward
    trunk acceleration of g, the equivalent of the uniform field (tested against
    ``CalcForceElementsContribution`` + ``CalcInverseDynamics``).

    Inputs: ``joint_state`` (16: the *delayed* estimate q̂, q̂̇ — LPF 0.01 s as built),
    ``base_state`` (12, model axes: trunk COM position, linear velocity, angular
    velocity, intrinsic Euler X-Y-Z angles — the as-built world-sensor vector §2.10),
    ``desired_acceleration`` (8). Output ``joint_torque`` (8, N·m, Geyer convention).

    Deviation from the as-built internal model (§6.5, §8 item 8): the true angular
    velocity is used (the RBT read ω as Euler rates) and the left hip roll is not
    mirrored; the trunk-COM offset and the 1-kg base slider of the RBT cannot affect
    the leg torques and are not reproduced.
    """

    def __init__(self, controller_plant, q_joint_index, v_joint_index, trunk_body, R_WM: RotationMatrix,
                 method: str = "compiled"):
        super().__init__()
        if method not in ("compiled", "drake"):
            raise ValueError(f"inverse dynamics method must be 'compiled' or 'drake', got {method!r}")
        self.method = method
        self._plant = controller_plant
        self._qi = np.asarray(q_joint_index, np.int64)
        self._vi = np.asarray(v_joint_index, np.int64)
        self._trunk = trunk_body
        self._R_WM = R_WM
        self._forces = MultibodyForces(controller_plant)  # stays zero (read only)
        self._iv = trunk_body.floating_velocities_start_in_v()
        # Gravity as an upward base acceleration: in a uniform field, M(v̇ + v̇_g) + C with the
        # trunk's translational acceleration v̇_g = −g (all joints and the trunk's rotation
        # unaccelerated) equals M v̇ + C − τ_g, the inverse dynamics with gravity, so no force
        # elements need evaluating (the controller plant has none besides gravity).
        self._vdot0 = np.zeros(controller_plant.num_velocities())
        self._vdot0[self._iv + 3 : self._iv + 6] = -np.asarray(controller_plant.gravity_field().gravity_vector())
        self._vdot0.setflags(write=False)
        self._nq = controller_plant.num_positions()
        self._R_WM_np = np.ascontiguousarray(R_WM.matrix())
        self._iq = trunk_body.floating_positions_start()
        self._x0 = controller_plant.GetPositionsAndVelocities(controller_plant.CreateDefaultContext()).copy()
        self._x0.setflags(write=False)
        self._rnea = self._compiled_constants() if method == "compiled" else None
        # Scratch (the controller plant's state vector, v̇, the last base state written, and for
        # the "drake" method a controller-plant context) lives in a cache entry of each Context,
        # as in Drake's InverseDynamics: two simulators of one diagram never share it. No
        # prerequisites: it is allocated once per Context and rewritten by every evaluation.
        self._scratch = self.DeclareCacheEntry(
            "scratch: controller-plant state, v̇, last base state, plant context",
            ValueProducer(allocate=lambda: AbstractValue.Make(self._new_scratch()), calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self.joint_state_port = self.DeclareVectorInputPort("joint_state", 2 * N_JOINTS)
        self.base_state_port = self.DeclareVectorInputPort("base_state", 12)
        self.desired_acceleration_port = self.DeclareVectorInputPort("desired_acceleration", N_JOINTS)
        self.joint_torque_port = self.DeclareVectorOutputPort("joint_torque", N_JOINTS, self._CalcTorque)

    def _new_scratch(self) -> dict:
        return {"x": self._x0.copy(), "vdot": self._vdot0.copy(), "base_key": None,
                "plant_context": self._plant.CreateDefaultContext() if self.method == "drake" else None}

    def _compiled_constants(self) -> tuple:
        """Chain geometry and leg inertias of the controller plant for :func:`leg_inverse_dynamics`."""
        plant = self._plant
        by_start = {}
        for i in range(plant.num_joints()):
            jt = plant.get_joint(JointIndex(i))
            if jt.num_positions() == 1:
                by_start[jt.position_start()] = jt
        joints = [by_start[int(qi)] for qi in self._qi]
        chain = chain_constants(plant, joints, self._trunk)
        mass, com, I_com = np.zeros(8), np.zeros((8, 3)), np.zeros((8, 3, 3))
        for k, jt in enumerate(joints):
            M = jt.child_body().default_spatial_inertia()
            mass[k], com[k] = M.get_mass(), M.get_com()
            I_com[k] = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        qd_index = (self._nq + self._vi).astype(np.int64)
        a_trunk = self._vdot0[self._iv + 3 : self._iv + 6].copy()  # −g: gravity as base acceleration
        iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB = chain
        return (iq, iv, q_index, qd_index, R_PF, p_PF, axes, R_MB, p_MB, mass, com, I_com, a_trunk)

    def _set_base(self, scratch: dict, base12) -> None:
        """Pose and velocity of the trunk (base) in the scratch state vector (skipped if unchanged)."""
        key = base12.tobytes()
        if key == scratch["base_key"]:
            return
        _base_state_into(scratch["x"], base12, self._R_WM_np, self._iq, self._nq + self._iv)
        scratch["base_key"] = key

    def torque(self, q8, qd8, base12, qdd8) -> np.ndarray:
        """Plain-function form of the block (same computation as the output port, own scratch)."""
        return self._torque(self._new_scratch(), np.concatenate([q8, qd8]), np.asarray(base12, float),
                            np.asarray(qdd8, float))

    def _torque(self, scratch: dict, joint_state, base12, qdd8) -> np.ndarray:
        x, vdot = scratch["x"], scratch["vdot"]
        self._set_base(scratch, base12)
        _scatter_joints(x, vdot, joint_state, qdd8, self._qi, self._nq + self._vi, self._vi)
        if self._rnea is not None:
            return leg_inverse_dynamics(x, qdd8, *self._rnea)
        ctx = scratch["plant_context"]
        self._plant.SetPositionsAndVelocities(ctx, x)
        return _gather(self._plant.CalcInverseDynamics(ctx, vdot, self._forces), self._vi)

    def _CalcTorque(self, context, output):
        scratch = self._scratch.get_mutable_cache_entry_value(context).GetMutableValueOrThrow()
        output.SetFromVector(self._torque(scratch, self.joint_state_port.Eval(context), self.base_state_port.Eval(context),
                                          self.desired_acceleration_port.Eval(context)))


@njit(cache=True)
def _chol4_solve(M, b):
    """Solve M x = b for a 4×4 symmetric positive-definite M (Cholesky, no allocation beyond x)."""
    n = 4
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = np.sqrt(s) if i == j else s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return x


@njit(cache=True)
def distribute_forces(tau8, R, iterations):
    """Iterative positive pseudo-inverse (MODEL_SPEC §6.6), per leg.

    ``F(1) = P τ``, ``F(k+1) = P (R min(F(k), 0))``, ``F̃ = Σ_k max(F(k), 0)`` for
    k = 1..iterations (as built: 6; the paper: 7). ``R`` is the 8×22 torque matrix
    (τ = R F, block diagonal per leg); ``P = Rᵀ (R Rᵀ)⁻¹`` is its Moore–Penrose
    pseudo-inverse (each 4×11 leg block has full row rank), applied by a Cholesky solve.
    """
    nj, nm = N_JOINTS_LEG, N_MUSCLES_LEG
    if not np.all(np.isfinite(tau8)):
        return np.full(2 * nm, np.nan)  # propagate, so that a diverging run is detected downstream
    F = np.zeros(2 * nm)
    M = np.empty((nj, nj))
    for leg in range(2):
        r0, c0 = leg * nj, leg * nm
        for i in range(nj):
            for j in range(nj):
                s = 0.0
                for k in range(nm):
                    s += R[r0 + i, c0 + k] * R[r0 + j, c0 + k]
                M[i, j] = s
        rhs = tau8[r0 : r0 + nj].copy()
        for _ in range(iterations):
            y = _chol4_solve(M, rhs)
            for i in range(nj):
                rhs[i] = 0.0
            for k in range(nm):
                fk = 0.0
                for i in range(nj):
                    fk += R[r0 + i, c0 + k] * y[i]
                if fk > 0.0:
                    F[c0 + k] += fk
                else:
                    for i in range(nj):
                        rhs[i] += R[r0 + i, c0 + k] * fk
    return F


def distribute_forces_nnls(tau8, R):
    """Non-negative least squares ``min ||R F − τ||, F ≥ 0`` per leg (option, paper ref. 64)."""
    from scipy.optimize import nnls  # lazy: scipy.optimize (heavy) only for the nnls option

    F = np.zeros(N_MUSCLES)
    for leg in range(2):
        rows = slice(leg * N_JOINTS_LEG, (leg + 1) * N_JOINTS_LEG)
        cols = slice(leg * N_MUSCLES_LEG, (leg + 1) * N_MUSCLES_LEG)
        F[cols], _ = nnls(R[rows, cols], tau8[rows])
    return F


FORCE_DISTRIBUTION_METHODS = {"as_built": 6, "paper": 7, "nnls": None}
#: pseudo-inverse applications that fit the authors' recorded fixed-trunk runs (walker.studies.authors_replay, issue 11)
AUTHORS_FIXED_ITERATIONS = 15


def excluded_columns(exclude=()) -> np.ndarray:
    """Column mask (22) of the moment-arm matrix: 0 for the muscles named in ``exclude``
    (short names such as ``"GAS"``, both legs, or full names such as ``"L_GAS"``), 1 otherwise."""
    short = [n.split("_", 1)[1] for n in MUSCLE_NAMES]
    mask = np.ones(N_MUSCLES)
    for name in exclude:
        hits = [i for i, (full, s) in enumerate(zip(MUSCLE_NAMES, short)) if name in (full, s)]
        if not hits:
            raise ValueError(f"force distribution: unknown muscle {name!r}; allowed: {', '.join(sorted(set(short)))} "
                             f"or {', '.join(MUSCLE_NAMES)}")
        mask[hits] = 0.0
    return mask


class ForceDistribution(LeafSystem):
    """Muscle forces F̃ ≥ 0 that produce the desired joint torques (MODEL_SPEC §6.6, eq. 13).

    ``method``: ``"as_built"`` (6 pseudo-inverse applications, the Simulink model),
    ``"paper"`` (7, as the paper states), ``"nnls"`` (exact non-negative least squares).
    ``iterations`` (optional) overrides the number of pseudo-inverse applications of the
    iterative methods (the authors' fixed-trunk runs fit 15, :mod:`walker.studies.authors_replay`).
    ``exclude``: muscles left out of the distribution (their columns of R are zeroed, so
    F̃ = 0 for them), e.g. ``("GAS",)`` as in some of the authors' fixed-trunk runs.
    Inputs ``joint_torque`` (8), ``moment_arms`` (176 = 8×22 row-major, τ = R F);
    output ``muscle_force`` (22, N). Direct feedthrough, stateless.
    """

    def __init__(self, method: str = "as_built", iterations: int | None = None, exclude=()):
        super().__init__()
        if method not in FORCE_DISTRIBUTION_METHODS:
            raise ValueError(f"force distribution method {method!r} not in {sorted(FORCE_DISTRIBUTION_METHODS)}")
        if iterations is not None:
            if method == "nnls":
                raise ValueError("force distribution: iterations apply to the pseudo-inverse methods, not to nnls")
            if not 1 <= int(iterations) <= 1000:
                raise ValueError(f"force distribution iterations = {iterations} is out of range: allowed [1, 1000]")
        self.method = method
        self._iterations = FORCE_DISTRIBUTION_METHODS[method] if iterations is None else int(iterations)
        self.exclude = tuple(exclude)
        self._keep = excluded_columns(self.exclude)
        self.joint_torque_port = self.DeclareVectorInputPort("joint_torque", N_JOINTS)
        self.moment_arms_port = self.DeclareVectorInputPort("moment_arms", N_JOINTS * N_MUSCLES)
        self.muscle_force_port = self.DeclareVectorOutputPort("muscle_force", N_MUSCLES, self._CalcForce)

    @property
    def iterations(self) -> int | None:
        return self._iterations

    def forces(self, tau8, R) -> np.ndarray:
        R = np.asarray(R, float)
        if self.exclude:
            R = R * self._keep
        if self._iterations is None:
            return distribute_forces_nnls(tau8, R)
        return distribute_forces(np.asarray(tau8, float), R, self._iterations)

    def _CalcForce(self, context, output):
        R = self.moment_arms_port.Eval(context).reshape(N_JOINTS, N_MUSCLES)
        output.SetFromVector(self.forces(self.joint_torque_port.Eval(context), R))


#: floor of f_l and f_v in the inverse muscle model (§6.7, §8 item 5)
FL_FV_FLOOR = float(raw()["muscles"]["shared"]["inverse_model_fl_fv_floor"])


def inverse_muscle(F_des, f_l, f_v, l_ce):
    """(S̃, u) of MODEL_SPEC §6.7 (paper eqs. 14–15).

    .. math::

        \\tilde S = \\frac{\\tilde F}{F_{max}\\,\\max(f_v, 5\\cdot10^{-5})\\,\\max(f_l, 5\\cdot10^{-5})},
        \\qquad u = \\frac{\\tilde S + h}{K_l} - l_{ce}

    ``f_l, f_v, l_ce`` are the *current* values of the plant's muscles. ``u`` [m] is
    the descending command: −u is the threshold length of the stretch reflex.
    """
    return _inverse_muscle(np.asarray(F_des, float), np.asarray(f_l, float), np.asarray(f_v, float), np.asarray(l_ce, float),
                           _MC.F_max, FL_FV_FLOOR, _MC.h, _MC.K_l)


_MC = muscle_constants()


@njit(cache=True)
def _inverse_muscle(F_des, f_l, f_v, l_ce, F_max, floor, h, K_l):
    S = F_des / (F_max * np.maximum(f_v, floor) * np.maximum(f_l, floor))
    return S, (S + h) / K_l - l_ce


class InverseMuscleModel(LeafSystem):
    """Inverse muscle model and stretch-reflex inversion (MODEL_SPEC §6.7).

    Inputs ``muscle_force`` (F̃, 22), ``force_length`` (f_l, 22), ``force_velocity``
    (f_v, 22), ``fiber_length`` (l_ce, 22, m). Outputs ``stimulation`` (S̃, 22) and
    ``descending_command`` (u, 22, m). Direct feedthrough, stateless.
    """

    def __init__(self):
        super().__init__()
        self.muscle_force_port = self.DeclareVectorInputPort("muscle_force", N_MUSCLES)
        self.force_length_port = self.DeclareVectorInputPort("force_length", N_MUSCLES)
        self.force_velocity_port = self.DeclareVectorInputPort("force_velocity", N_MUSCLES)
        self.fiber_length_port = self.DeclareVectorInputPort("fiber_length", N_MUSCLES)
        self.descending_command_port = self.DeclareVectorOutputPort("descending_command", N_MUSCLES, self._CalcCommand)
        self.stimulation_port = self.DeclareVectorOutputPort("stimulation", N_MUSCLES, self._CalcStimulation)

    def _eval(self, context):
        return inverse_muscle(
            self.muscle_force_port.Eval(context),
            self.force_length_port.Eval(context),
            self.force_velocity_port.Eval(context),
            self.fiber_length_port.Eval(context),
        )

    def _CalcCommand(self, context, output):
        output.SetFromVector(self._eval(context)[1])

    def _CalcStimulation(self, context, output):
        output.SetFromVector(self._eval(context)[0])
