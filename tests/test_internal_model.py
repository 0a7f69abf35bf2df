"""Internal model (MODEL_SPEC §6.5–6.7): inverse dynamics, force distribution, inverse muscle model."""
import numpy as np
import pytest

from walker.supraspinal import minjerk
from walker.body.plant import R_WM, make_controller_plant
from walker.muscles.mtu import moment_arm_matrix
from walker.model.params import N_MUSCLES, initial_joint_angles, muscle_constants, raw
from walker.supraspinal.internal_model import (
    FL_FV_FLOOR, ForceDistribution, InverseDynamics, InverseMuscleModel, distribute_forces, distribute_forces_nnls,
)

G = 9.81
BASE_UPRIGHT = np.array([0.0, 1.5, 0.0] + [0.0] * 9)


@pytest.fixture(scope="module")
def inv_dyn():
    plant, body = make_controller_plant()
    return InverseDynamics(plant, body.q_joint_index, body.v_joint_index, body.trunk, R_WM)


def _straight_leg_gravity_torque(qhp):
    """Closed form: hip-pitch torque holding a straight leg (knee π, ankle π/2) at rest, upright trunk."""
    b = raw()["body"]
    pts = [(b["thigh"]["mass_kg"], np.array([0.0, -0.16])), (b["shank"]["mass_kg"], np.array([0.0, -0.46 - 0.18])),
           (b["foot"]["mass_kg"], np.array([0.02, -0.92 - 0.01]))]
    phi = np.pi - qhp
    c, s = np.cos(phi), np.sin(phi)
    return -G * sum(m * (c * p[0] - s * p[1]) for m, p in pts)


@pytest.mark.parametrize("qhp", [np.pi, 2.6, 2.2, 3.5])
def test_inverse_dynamics_static_hip_torque_equals_the_closed_form(inv_dyn, qhp):
    q = np.array([qhp, 0.0, np.pi, np.pi / 2] * 2)
    tau = inv_dyn.torque(q, np.zeros(8), BASE_UPRIGHT, np.zeros(8))
    assert tau[0] == pytest.approx(_straight_leg_gravity_torque(qhp), abs=1e-6)
    assert tau[4] == pytest.approx(_straight_leg_gravity_torque(qhp), abs=1e-6)


def test_inverse_dynamics_inertial_term_about_the_knee(inv_dyn):
    """Horizontal shank (knee at 90°, thigh vertical): knee torque = I_knee q̈ + gravity of shank and foot."""
    b = raw()["body"]
    q = np.array([np.pi, 0.0, np.pi / 2, np.pi / 2] * 2)
    t0 = inv_dyn.torque(q, np.zeros(8), BASE_UPRIGHT, np.zeros(8))
    acc = np.zeros(8)
    acc[2] = 10.0
    t1 = inv_dyn.torque(q, np.zeros(8), BASE_UPRIGHT, acc)
    m_s, m_f = b["shank"]["mass_kg"], b["foot"]["mass_kg"]
    # inertia of shank + foot about the knee axis (z): parallel axis; foot COM at ankle + Rz(-π/2 rotation chain)
    I_s = b["shank"]["inertia_about_com_kgm2_diag_xyz"][2] + m_s * 0.18**2
    # foot frame relative to shank: Rz(π/2 − qA) = I at qA = π/2; foot COM [0.02, −0.01] from the ankle [0, −0.46]
    r_f = np.array([0.02, -0.47])
    I_f = b["foot"]["inertia_about_com_kgm2_diag_xyz"][2] + m_f * (r_f @ r_f)
    assert (t1 - t0)[2] == pytest.approx((I_s + I_f) * 10.0, rel=1e-6)


def _stepping_movement(n=101, T=0.5):
    """A stepping swing of the left leg (sinusoid postures of the paper's Fig. 4), min-jerk in T."""
    qa = np.array([2.7365, 0.1174, 1.8830, 1.4415])
    qb = np.array([2.2357, -0.1174, 3.0791, 2.0450])
    t = np.linspace(0, T, n)
    x, v, a = minjerk.trajectory(qa, qb, T, t)
    q0 = initial_joint_angles()
    Q = np.tile(q0, (n, 1))
    Q[:, :4] = x
    V = np.zeros((n, 8))
    V[:, :4] = v
    A = np.zeros((n, 8))
    A[:, :4] = a
    return Q, V, A


def test_force_distribution_is_non_negative_and_reproduces_stepping_torques_within_3_Nm(inv_dyn):
    """Paper: the 7-iteration scheme reproduces τ̃ 'with an RMS error below 3 N per joint for a usual stepping movement'."""
    Q, V, A = _stepping_movement()
    res = {"as_built": [], "paper": [], "nnls": []}
    for q, v, a in zip(Q, V, A):
        tau = inv_dyn.torque(q, v, BASE_UPRIGHT, a)
        R = np.asarray(moment_arm_matrix(q))
        for name, F in (("as_built", distribute_forces(tau, R, 6)), ("paper", distribute_forces(tau, R, 7)),
                        ("nnls", distribute_forces_nnls(tau, R))):
            assert np.all(F >= 0)
            res[name].append((R @ F - tau)[:4])
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in res.items()}
    assert np.all(rms["as_built"] < 3.0), rms
    assert np.all(rms["paper"] <= rms["as_built"] + 1e-9)
    assert np.all(rms["nnls"] <= rms["as_built"] + 1e-6)


def test_force_distribution_residual_shrinks_with_every_iteration():
    """A pure hip-flexion torque needs HFL and RF; RF's knee extension must be cancelled by flexors,
    which the iteration finds step by step: the torque residual falls monotonically."""
    q = initial_joint_angles()
    R = np.asarray(moment_arm_matrix(q))
    tau = np.zeros(8)
    tau[0] = -20.0
    res = [np.linalg.norm(R @ distribute_forces(tau, R, k) - tau) for k in range(1, 9)]
    assert all(b < a for a, b in zip(res, res[1:])), res
    assert res[5] < 0.05 * 20.0  # as built (6): within 5 % of the commanded torque
    F = distribute_forces(tau, R, 6)
    assert F[2] > 0 and F[5] > 0  # HFL and RF carry the flexion
    fd = ForceDistribution("as_built")
    ctx = fd.CreateDefaultContext()
    fd.GetInputPort("joint_torque").FixValue(ctx, tau)
    fd.GetInputPort("moment_arms").FixValue(ctx, R.ravel())
    np.testing.assert_allclose(fd.GetOutputPort("muscle_force").Eval(ctx), F)
    with pytest.raises(ValueError, match="not in"):
        ForceDistribution("seven")


def test_inverse_muscle_model_floors_and_command():
    mc = muscle_constants()
    F = np.full(N_MUSCLES, 100.0)
    f_l = np.full(N_MUSCLES, 0.5)
    f_v = np.zeros(N_MUSCLES)  # t = 0: tendon slack, f_v = 0 → floored at 5e-5
    lce = mc.l_opt.copy()
    imm = InverseMuscleModel()
    ctx = imm.CreateDefaultContext()
    for name, v in (("muscle_force", F), ("force_length", f_l), ("force_velocity", f_v), ("fiber_length", lce)):
        imm.GetInputPort(name).FixValue(ctx, v)
    S = imm.GetOutputPort("stimulation").Eval(ctx)
    np.testing.assert_allclose(S, 100.0 / (mc.F_max * FL_FV_FLOOR * 0.5))
    np.testing.assert_allclose(imm.GetOutputPort("descending_command").Eval(ctx), (S + mc.h) / mc.K_l - lce)


def test_inverse_dynamics_feedthrough(inv_dyn):
    out = inv_dyn.GetOutputPort("joint_torque").get_index()
    assert all(inv_dyn.HasDirectFeedthrough(i, out) for i in range(inv_dyn.num_input_ports()))


def test_inverse_dynamics_base_state_matches_drake_pose_setters(inv_dyn):
    """The compiled trunk-pose writer equals Drake's SetFreeBodyPose/SpatialVelocity."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.math import SpatialVelocity

    base = np.array([0.1, 1.3, -0.05, 1.2, 0.1, -0.2, 0.03, -0.02, 0.1, -0.01, 0.02, -0.17])
    scratch = inv_dyn._new_scratch()
    inv_dyn._set_base(scratch, base)
    plant = inv_dyn._plant
    plant_ctx = plant.CreateDefaultContext()
    a, b, c = base[9:]
    R_MB = RotationMatrix.MakeXRotation(a) @ RotationMatrix.MakeYRotation(b) @ RotationMatrix.MakeZRotation(c)
    Rwm = R_WM.matrix()
    plant.SetFreeBodyPose(plant_ctx, inv_dyn._trunk, RigidTransform(R_WM @ R_MB, Rwm @ base[:3]))
    plant.SetFreeBodySpatialVelocity(plant_ctx, inv_dyn._trunk, SpatialVelocity(Rwm @ base[6:9], Rwm @ base[3:6]))
    x_ref = plant.GetPositionsAndVelocities(plant_ctx)
    fl = slice(inv_dyn._iq, inv_dyn._iq + 7)
    q_ref, q_got = x_ref[fl], scratch["x"][fl]
    q_got = q_got if np.dot(q_ref[:4], q_got[:4]) > 0 else np.concatenate([-q_got[:4], q_got[4:]])
    np.testing.assert_allclose(q_got, q_ref, atol=1e-12)
    nq = plant.num_positions()
    fv = slice(nq + inv_dyn._iv, nq + inv_dyn._iv + 6)
    np.testing.assert_allclose(scratch["x"][fv], x_ref[fv], atol=1e-12)


@pytest.mark.parametrize("method", ["compiled", "drake"])
def test_inverse_dynamics_equals_drakes_with_gravity_force_elements(method):
    """The block's compiled recursive Newton-Euler (default) and its Drake route, both with
    gravity as an upward trunk acceleration, against Drake's CalcForceElementsContribution +
    CalcInverseDynamics with the trunk unaccelerated: moving, tilted, rotating trunks and
    arbitrary joint states."""
    from pydrake.multibody.tree import MultibodyForces

    plant, body = make_controller_plant()
    inv_dyn = InverseDynamics(plant, body.q_joint_index, body.v_joint_index, body.trunk, R_WM, method=method)
    rng = np.random.default_rng(11)
    for _ in range(5):
        base = np.concatenate([[0.1, 1.3, -0.05], rng.normal(0, 1, 3), rng.normal(0, 1, 3), rng.normal(0, 0.3, 3)])
        q, qd, qdd = initial_joint_angles() + rng.normal(0, 0.3, 8), rng.normal(0, 3, 8), rng.normal(0, 50, 8)
        scratch = inv_dyn._new_scratch()
        tau = inv_dyn._torque(scratch, np.concatenate([q, qd]), base, qdd)
        np.testing.assert_array_equal(tau, inv_dyn.torque(q, qd, base, qdd))  # the plain-function form
        ctx = plant.CreateDefaultContext()
        plant.SetPositionsAndVelocities(ctx, scratch["x"])  # the state the block has just written
        vdot = np.zeros(plant.num_velocities())
        vdot[inv_dyn._vi] = qdd
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(ctx, forces)
        ref = plant.CalcInverseDynamics(ctx, vdot, forces)[inv_dyn._vi]
        np.testing.assert_allclose(tau, ref, rtol=1e-9, atol=1e-9)
