"""The body against MODEL_SPEC §2: inertias, Geyer joint conventions, the recorded initial
state and sensors, torque signs, soft limits, fixed trunk, contact."""
from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable, RotationalInertia, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from walker.body import sdf_gen
from walker.body.plant import (
    DEFAULT_CONTACT_SOLVER,
    NEUTRAL_JOINT_ANGLES,
    R_WM,
    TRUNK_INERTIA_BODY,
    JointLimits,
    add_body,
    available_contact_solvers,
    drake_version,
    failure_reason,
    joint_limit_torque,
    make_controller_plant,
    model_to_world,
    world_to_model,
)
from walker.model.params import JOINT_NAMES, LEGS, initial_joint_angles, joint_index, mat_file, raw
from walker.model.scenario import ScenarioError, load_scenario
from walker.sensors.vestibular import body_frame_sensors, euler_xyz_intrinsic, heading_frame
from walker.studies.walking import WalkScenario

BODY = raw()["body"]
IC = raw()["initial_conditions"]["trunk"]
DEG = np.pi / 180


def _build(**kwargs):
    builder = DiagramBuilder()
    body = add_body(builder, **kwargs)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = body.plant.GetMyContextFromRoot(context)
    body.plant.get_applied_generalized_force_input_port().FixValue(
        plant_context, np.zeros(body.plant.num_velocities())
    )
    return body, diagram, context, plant_context


@pytest.fixture(scope="module")
def floating():
    return _build(contact_approximation="sap")


@pytest.fixture(scope="module")
def fixed():
    return _build(fixed_trunk=True)


def _initial_trunk_rotation() -> RotationMatrix:
    """R = Ry(qY0) Rz(qP0) Rx(qR0) in model axes (MODEL_SPEC §2.9)."""
    return (
        RotationMatrix.MakeYRotation(IC["qY0"])
        @ RotationMatrix.MakeZRotation(IC["qP0"])
        @ RotationMatrix.MakeXRotation(IC["qR0"])
    )


def _set_walking_ic(body, plant_context):
    body.set_joint_state(plant_context, initial_joint_angles(), np.zeros(8))
    body.set_trunk_state(
        plant_context, IC["position_m"], _initial_trunk_rotation(), IC["velocity_m_s"],
        IC["angular_velocity_world_rad_s"],
    )


# --------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------
def test_model_world_rotation():
    # model y (up) -> Drake z; model z (right) -> Drake -y; x stays forward.
    np.testing.assert_allclose(model_to_world([0, 1, 0]), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(model_to_world([0, 0, 1]), [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(model_to_world([1, 0, 0]), [1, 0, 0], atol=1e-15)
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(world_to_model(model_to_world(v)), v, atol=1e-15)
    np.testing.assert_allclose(R_WM.matrix() @ v[0], model_to_world(v[0]), atol=1e-15)


# --------------------------------------------------------------------------------------
# SDF, names, no actuators
# --------------------------------------------------------------------------------------
def _sdf_tokens(text: str):
    """(tag path, attributes, whitespace-separated text tokens) of every element, in document order."""
    import xml.etree.ElementTree as ET

    out = []

    def walk(el, path):
        p = f"{path}/{el.tag}"
        out.append((p, dict(el.attrib), (el.text or "").split()))
        for child in el:
            walk(child, p)

    walk(ET.fromstring(text), "")
    return out


def test_committed_sdf_is_current():
    """The committed SDF equals a fresh ``walker_sdf()`` element by element; numbers to 1e-12.

    Numbers are compared with a tolerance, not as text: another CPU or numpy build turns an
    exact 0 into 1e-21 (seen on a fresh clone on another machine).
    """
    committed = _sdf_tokens(sdf_gen.DEFAULT_SDF_PATH.read_text())
    fresh = _sdf_tokens(sdf_gen.walker_sdf())
    stale = "sdf/walker.sdf is stale: run `python -m walker.body.sdf_gen`"
    assert [(p, a) for p, a, _ in committed] == [(p, a) for p, a, _ in fresh], stale
    for (path, _, a), (_, _, b) in zip(committed, fresh):
        assert len(a) == len(b), f"{stale} ({path}: {a} vs {b})"
        for x, y in zip(a, b):
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                assert x == y, f"{stale} ({path}: {x!r} vs {y!r})"
            else:
                assert abs(fx - fy) <= 1e-12 * max(1.0, abs(fx), abs(fy)), f"{stale} ({path}: {x} vs {y})"


def test_names_and_no_actuators(floating):
    body, *_ = floating
    plant = body.plant
    assert plant.num_actuators() == 0
    assert [j.name() for j in body.joints] == list(JOINT_NAMES)
    for leg in LEGS:
        for link in ("hip", "thigh", "shank", "foot"):
            assert plant.HasBodyNamed(f"{leg}_{link}", body.model_instance)
    assert plant.HasBodyNamed("trunk", body.model_instance)
    assert all(j.type_name() == "revolute" for j in body.joints)
    assert plant.num_positions() == 15 and plant.num_velocities() == 14
    ctrl, cbody = make_controller_plant()
    assert ctrl.num_actuators() == 0 and ctrl.num_velocities() == 14
    np.testing.assert_array_equal(cbody.q_joint_index, body.q_joint_index)
    np.testing.assert_array_equal(cbody.v_joint_index, body.v_joint_index)
    assert cbody.scene_graph is None


def test_contact_geometry_and_filters(floating):
    body, *_ = floating
    inspector = body.scene_graph.model_inspector()
    r = BODY["foot"]["contact_sphere"]["radius_m"]
    for leg in LEGS:
        ids = body.contact_geometries[leg]
        assert len(ids) == 4
        for g in ids:
            assert inspector.GetShape(g).radius() == r
            assert not inspector.CollisionFiltered(g, body.ground_geometry)
            props = inspector.GetProximityProperties(g)
            assert props.GetProperty("material", "point_contact_stiffness") == 2 * 58860.0
            assert props.GetProperty("material", "relaxation_time") == pytest.approx(0.015)
            friction = props.GetProperty("material", "coulomb_friction")
            assert (friction.static_friction(), friction.dynamic_friction()) == (0.9, 0.8)
    # only sphere-vs-ground contact exists in the original model (§2.7)
    assert inspector.CollisionFiltered(body.contact_geometries["left"][0], body.contact_geometries["right"][0])
    assert inspector.NumGeometriesWithRole(Role.kProximity) == 9


def test_controller_plant_matches_plant(floating):
    """Same dynamics model: equal mass matrix and gravity forces at the walking state
    (with the sphere masses folded in; by default the controller's feet are model_14dof's 1.25 kg)."""
    body, _, _, pc = floating
    _set_walking_ic(body, pc)
    default, _ = make_controller_plant()
    assert default.CalcTotalMass(default.CreateDefaultContext()) == pytest.approx(80.0, abs=1e-12)
    assert default.GetBodyByName("left_foot").default_mass() == BODY["foot"]["mass_kg"]
    ctrl, cbody = make_controller_plant(fold_sphere_mass=True)
    cc = ctrl.CreateDefaultContext()
    ctrl.SetPositionsAndVelocities(cc, body.plant.GetPositionsAndVelocities(pc))
    np.testing.assert_allclose(ctrl.CalcMassMatrix(cc), body.plant.CalcMassMatrix(pc), atol=1e-12)
    np.testing.assert_allclose(
        ctrl.CalcGravityGeneralizedForces(cc), body.plant.CalcGravityGeneralizedForces(pc), atol=1e-9
    )


def test_state_selector_and_torque_map(floating):
    body, *_ = floating
    plant = body.plant
    nq, nv = plant.num_positions(), plant.num_velocities()
    x = np.arange(nq + nv, dtype=float)
    sel = body.joint_state_selector()
    ctx = sel.CreateDefaultContext()
    sel.get_input_port().FixValue(ctx, x)
    np.testing.assert_array_equal(
        sel.get_output_port().Eval(ctx), np.concatenate([x[body.q_joint_index], x[nq + body.v_joint_index]])
    )
    gain = body.joint_torque_to_generalized_force()
    ctx = gain.CreateDefaultContext()
    tau8 = np.arange(1.0, 9.0)
    gain.get_input_port().FixValue(ctx, tau8)
    tau = gain.get_output_port().Eval(ctx)
    assert tau.shape == (nv,)
    np.testing.assert_array_equal(tau[body.v_joint_index], tau8)
    assert np.count_nonzero(tau) == 8  # nothing on the floating base


# --------------------------------------------------------------------------------------
# masses and inertias (MODEL_SPEC §2.2)
# --------------------------------------------------------------------------------------
def _spatial_inertia_of(body, plant_context, frame_name, body_names):
    plant = body.plant
    idx = [plant.GetBodyByName(n, body.model_instance).index() for n in body_names]
    return plant.CalcSpatialInertia(plant_context, plant.GetFrameByName(frame_name, body.model_instance), idx)


def test_total_mass(floating):
    body, _, _, pc = floating
    m = body.plant.CalcTotalMass(pc)
    assert abs(m - 80.0) <= 0.01
    assert m == pytest.approx(80.008, abs=1e-12)  # 80 kg + 8 spheres of 1 g


@pytest.mark.parametrize("segment", ["thigh", "shank"])
def test_leg_segment_inertia(floating, segment):
    body, _, _, pc = floating
    seg = BODY[segment]
    for leg in LEGS:
        M = _spatial_inertia_of(body, pc, f"{leg}_{segment}", [f"{leg}_{segment}"])
        assert M.get_mass() == pytest.approx(seg["mass_kg"], abs=1e-12)
        np.testing.assert_allclose(M.get_com(), seg["com_in_frame_m"], atol=1e-12)
        I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(I_com, np.diag(seg["inertia_about_com_kgm2_diag_xyz"]), atol=1e-12)


def test_trunk_inertia(floating):
    body, _, _, pc = floating
    tr = BODY["trunk"]
    M = _spatial_inertia_of(body, pc, "trunk", ["trunk", TRUNK_INERTIA_BODY])
    assert M.get_mass() == pytest.approx(tr["mass_kg"], abs=1e-12)
    np.testing.assert_allclose(M.get_com(), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(
        M.CalcRotationalInertia().CopyToFullMatrix3(), np.diag(tr["inertia_about_com_kgm2_diag_xyz"]), atol=1e-12
    )
    # The massless intermediate hip links carry nothing.
    for leg in LEGS:
        assert body.plant.GetBodyByName(f"{leg}_hip").default_mass() == 0.0


def test_foot_inertia(floating):
    """Foot (1.25 kg, COM [0.02, -0.01, 0], diag(0.0007, 0.005, 0.005)) + 4 × 1 g spheres."""
    body, _, _, pc = floating
    ft = BODY["foot"]
    expected = SpatialInertia.MakeFromCentralInertia(
        ft["mass_kg"], np.array(ft["com_in_frame_m"], float), RotationalInertia(*ft["inertia_about_com_kgm2_diag_xyz"])
    )
    for p in ft["contact_points_in_frame_m"].values():
        expected += SpatialInertia.MakeFromCentralInertia(
            ft["contact_sphere"]["mass_kg"], np.array(p, float), RotationalInertia(0, 0, 0)
        )
    for leg in LEGS:
        M = _spatial_inertia_of(body, pc, f"{leg}_foot", [f"{leg}_foot"])
        np.testing.assert_allclose(M.CopyToFullMatrix6(), expected.CopyToFullMatrix6(), atol=1e-12)
    m, com, I = sdf_gen.foot_inertia(fold_sphere_mass=False)
    assert m == ft["mass_kg"]
    np.testing.assert_array_equal(com, ft["com_in_frame_m"])
    np.testing.assert_array_equal(np.diag(I), ft["inertia_about_com_kgm2_diag_xyz"])


# --------------------------------------------------------------------------------------
# Geyer joint conventions (MODEL_SPEC §2.3), fixed trunk at (0, 1.5, 0), upright
# --------------------------------------------------------------------------------------
def _kin(body, pc, q8):
    body.set_joint_state(pc, q8)
    return body.hip_positions(pc), body.knee_positions(pc), body.ankle_positions(pc), body.contact_point_positions(pc)


def test_neutral_pose_leg_straight_foot_flat(fixed):
    body, _, _, pc = fixed
    hip, knee, ankle, cp = _kin(body, pc, NEUTRAL_JOINT_ANGLES)
    for i, sz in enumerate((-1, 1)):  # left hip at -z
        np.testing.assert_allclose(hip[i], [0, 1.5 - 0.35, sz * 0.1], atol=1e-12)
        np.testing.assert_allclose(knee[i], [0, 1.15 - 0.46, sz * 0.1], atol=1e-12)
        np.testing.assert_allclose(ankle[i], [0, 1.15 - 0.92, sz * 0.1], atol=1e-12)
        pts = BODY["foot"]["contact_points_in_frame_m"]
        expected = np.array([pts[k] for k in sdf_gen.CONTACT_POINTS]) + ankle[i]
        np.testing.assert_allclose(cp[i], expected, atol=1e-12)  # foot frame = trunk axes
        np.testing.assert_allclose(cp[i][:, 1], 0.15, atol=1e-12)  # flat sole


def _leg_pose(**changes):
    q = NEUTRAL_JOINT_ANGLES.copy()
    for name, val in changes.items():
        leg, joint = name.split("__")
        q[joint_index(leg, joint)] = val
    return q


def test_hip_pitch_flexion_moves_knee_forward(fixed):
    body, _, _, pc = fixed
    for leg in LEGS:
        _, knee, _, _ = _kin(body, pc, _leg_pose(**{f"{leg}__hip_pitch": np.pi - 0.3}))
        i = LEGS.index(leg)
        np.testing.assert_allclose(knee[i][:2], [0.46 * np.sin(0.3), 1.15 - 0.46 * np.cos(0.3)], atol=1e-12)


def test_hip_roll_abduction(fixed):
    body, _, _, pc = fixed
    _, _, ankle, _ = _kin(body, pc, _leg_pose(left__hip_roll=0.2, right__hip_roll=0.2))
    np.testing.assert_allclose(ankle[0][2], -0.1 - 0.92 * np.sin(0.2), atol=1e-12)  # left toward -z
    np.testing.assert_allclose(ankle[1][2], +0.1 + 0.92 * np.sin(0.2), atol=1e-12)  # right toward +z


def test_knee_flexion_moves_ankle_back(fixed):
    body, _, _, pc = fixed
    for i, leg in enumerate(LEGS):
        _, knee, ankle, _ = _kin(body, pc, _leg_pose(**{f"{leg}__knee": np.pi - 0.5}))
        np.testing.assert_allclose(ankle[i][:2] - knee[i][:2], [-0.46 * np.sin(0.5), -0.46 * np.cos(0.5)], atol=1e-12)


def test_ankle_plantarflexion_points_toes_down(fixed):
    body, _, _, pc = fixed
    for i, leg in enumerate(LEGS):
        _, _, ankle, cp = _kin(body, pc, _leg_pose(**{f"{leg}__ankle": np.pi / 2 + 0.3}))
        heel, ball = cp[i][0], cp[i][2]
        assert ball[1] < heel[1] - 0.05
        # foot frame rotated by Rz(-0.3): sole direction (1, 0) -> (cos, -sin)
        np.testing.assert_allclose((ball - heel)[:2], 0.2 * np.array([np.cos(0.3), -np.sin(0.3)]), atol=1e-12)


# --------------------------------------------------------------------------------------
# The recorded walking initial state (MODEL_SPEC §2.9, §2.10, App. B)
# --------------------------------------------------------------------------------------
def test_initial_state_kinematics(floating):
    body, _, _, pc = floating
    _set_walking_ic(body, pc)
    ankle = body.ankle_positions(pc)
    np.testing.assert_allclose(ankle[0], [0.040, 0.080, -0.100], atol=1e-3)
    np.testing.assert_allclose(ankle[1], [-0.526, 0.142, 0.066], atol=1e-3)
    cp = body.contact_point_positions(pc)
    np.testing.assert_allclose(cp[0][:, 1], 0.0, atol=1e-3)  # left foot flat on the ground
    assert cp[0][0, 0] == pytest.approx(0.0, abs=1e-3) and cp[0][2, 0] == pytest.approx(0.2, abs=1e-3)
    assert np.all((cp[1][:, 1] > 0.015) & (cp[1][:, 1] < 0.075))  # right foot in the air
    assert body.failure_reason(pc) is None


def test_initial_body_frame_sensors(floating):
    body, _, _, pc = floating
    _set_walking_ic(body, pc)
    fk = body.forward_kinematics(pc)
    s = body_frame_sensors(fk.p_trunk, fk.v_trunk, fk.p_hip[0], fk.p_hip[1], fk.p_ankle[0], fk.p_ankle[1])
    np.testing.assert_allclose(s, mat_file("init_sensor_body")[:11], atol=1e-4)
    # heading frame is a rotation about y
    R_h = heading_frame(fk.p_hip[0], fk.p_hip[1])
    np.testing.assert_allclose(R_h @ R_h.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R_h[1], [0, 1, 0])


def test_initial_world_sensors(floating):
    """init_sensor_world = [p_T, v_T, w_world, EulerXYZ] and the trunk-frame rate (§2.9)."""
    body, _, _, pc = floating
    _set_walking_ic(body, pc)
    fk = body.forward_kinematics(pc)
    w = mat_file("init_sensor_world")
    np.testing.assert_allclose(fk.p_trunk, w[0:3], atol=1e-12)
    np.testing.assert_allclose(fk.v_trunk, w[3:6], atol=1e-12)
    np.testing.assert_allclose(fk.w_trunk, w[6:9], atol=1e-10)
    np.testing.assert_allclose(euler_xyz_intrinsic(fk.R_trunk), w[9:12], atol=1e-7)
    np.testing.assert_allclose(
        fk.R_trunk.T @ fk.w_trunk, IC["angular_velocity_follower_frame_rad_s"], rtol=1e-5, atol=1e-9
    )


# --------------------------------------------------------------------------------------
# Torque signs (MODEL_SPEC §2.3 consequences), gravity compensated, from rest
# --------------------------------------------------------------------------------------
POSE = np.array([np.pi - 0.3, 0.05, np.pi - 0.4, np.pi / 2 + 0.1] * 2)


def _joint_accel(body, pc, tau8):
    """q̈ = M⁻¹ (B tau8) at rest with gravity compensated, B from the actual MatrixGain."""
    gain = body.joint_torque_to_generalized_force()
    gctx = gain.CreateDefaultContext()
    gain.get_input_port().FixValue(gctx, tau8)
    tau = gain.get_output_port().Eval(gctx)
    M = body.plant.CalcMassMatrix(pc)
    return np.linalg.solve(M, tau)


@pytest.mark.parametrize("which", ["fixed", "floating"])
def test_positive_torque_increases_joint_angle(which, fixed, floating):
    body, _, _, pc = fixed if which == "fixed" else floating
    if which == "floating":
        body.set_trunk_state(pc, [0, 1.5, 0])
    body.set_joint_state(pc, POSE)
    for k in range(8):
        vd = _joint_accel(body, pc, np.eye(8)[k])
        assert vd[body.v_joint_index[k]] > 0, JOINT_NAMES[k]


def test_positive_torque_directions(fixed):
    """+hip pitch extends (knee goes back), +hip roll abducts, +knee extends (ankle goes
    forward), +ankle plantarflexes (toes go down)."""
    body, _, _, pc = fixed
    plant = body.plant
    body.set_joint_state(pc, POSE)

    def point_accel(frame, p_F, vd):  # at rest: a = J vd (model frame)
        J = plant.CalcJacobianTranslationalVelocity(
            pc, JacobianWrtVariable.kV, frame, np.asarray(p_F, float), plant.world_frame(), plant.world_frame()
        )
        return world_to_model(J @ vd)

    for i, leg in enumerate(LEGS):
        o = np.zeros(3)
        vd = _joint_accel(body, pc, np.eye(8)[joint_index(leg, "hip_pitch")])
        a_knee = point_accel(body.shank_frames[leg], o, vd)
        assert a_knee[0] < 0  # knee backward = hip extension
        vd = _joint_accel(body, pc, np.eye(8)[joint_index(leg, "hip_roll")])
        a_knee = point_accel(body.shank_frames[leg], o, vd)
        assert a_knee[2] * (-1 if leg == "left" else 1) > 0  # outward = abduction
        vd = _joint_accel(body, pc, np.eye(8)[joint_index(leg, "knee")])
        a = point_accel(body.foot_frames[leg], o, vd) - point_accel(body.shank_frames[leg], o, vd)
        r = body.ankle_positions(pc)[i] - body.knee_positions(pc)[i]
        assert r[0] * a[1] - r[1] * a[0] > 0  # ankle swings forward (ccw in x-y) = extension
        vd = _joint_accel(body, pc, np.eye(8)[joint_index(leg, "ankle")])
        ball = BODY["foot"]["contact_points_in_frame_m"]["ball_plus_z"]
        a = point_accel(body.foot_frames[leg], ball, vd) - point_accel(body.foot_frames[leg], o, vd)
        assert a[1] < 0  # toes down


# --------------------------------------------------------------------------------------
# Soft joint limits (MODEL_SPEC §2.5)
# --------------------------------------------------------------------------------------
K_STOP = 0.3 / DEG  # N m / rad
W_MAX = 1.0 * DEG  # rad / s
Q_MIN = np.array([25, -15, 25, 70] * 2) * DEG
Q_MAX = np.array([230, 50, 175, 130] * 2) * DEG


def test_joint_limits_zero_inside():
    q = (Q_MIN + Q_MAX) / 2
    np.testing.assert_array_equal(joint_limit_torque(q, np.full(8, 5.0)), np.zeros(8))
    np.testing.assert_array_equal(joint_limit_torque(Q_MAX, np.full(8, 5.0)), np.zeros(8))  # boundary: off


def test_joint_limits_closed_form():
    dq = 2 * DEG
    # above q_max, at rest: pure spring pushing back
    np.testing.assert_allclose(joint_limit_torque(Q_MAX + dq, np.zeros(8)), -K_STOP * dq * np.ones(8), rtol=1e-12)
    # above q_max moving further out at 0.5 deg/s: (1 + 0.5) times the spring
    np.testing.assert_allclose(
        joint_limit_torque(Q_MAX + dq, np.full(8, 0.5 * DEG)), -K_STOP * dq * 1.5 * np.ones(8), rtol=1e-12
    )
    # above q_max returning faster than w_max: the stop lets go
    np.testing.assert_array_equal(joint_limit_torque(Q_MAX + dq, np.full(8, -1.5 * DEG)), np.zeros(8))
    # below q_min at rest, and moving further in at 2 deg/s: 1 + 2 = 3
    np.testing.assert_allclose(joint_limit_torque(Q_MIN - dq, np.zeros(8)), K_STOP * dq * np.ones(8), rtol=1e-12)
    np.testing.assert_allclose(
        joint_limit_torque(Q_MIN - dq, np.full(8, -2 * DEG)), K_STOP * dq * 3 * np.ones(8), rtol=1e-12
    )
    np.testing.assert_array_equal(joint_limit_torque(Q_MIN - dq, np.full(8, 1.5 * DEG)), np.zeros(8))
    # knee engages 5 deg before full extension
    q = NEUTRAL_JOINT_ANGLES.copy()
    tau = joint_limit_torque(q, np.zeros(8))
    np.testing.assert_allclose(tau[[2, 6]], -K_STOP * 5 * DEG, rtol=1e-12)
    assert np.count_nonzero(tau) == 2


def test_joint_limits_block():
    block = JointLimits()
    assert block.get_input_port(0).get_name() == "joint_state" and block.get_input_port(0).size() == 16
    assert block.get_output_port(0).get_name() == "joint_torque" and block.get_output_port(0).size() == 8
    assert block.HasDirectFeedthrough(0, 0)
    assert block.num_continuous_states() == 0 and block.num_discrete_state_groups() == 0
    ctx = block.CreateDefaultContext()
    q = Q_MAX + np.linspace(0.01, 0.08, 8)
    qd = np.linspace(-0.01, 0.01, 8)
    block.get_input_port(0).FixValue(ctx, np.concatenate([q, qd]))
    np.testing.assert_array_equal(block.get_output_port(0).Eval(ctx), joint_limit_torque(q, qd))


# --------------------------------------------------------------------------------------
# Stop conditions (MODEL_SPEC §2.8)
# --------------------------------------------------------------------------------------
def test_failure_reason():
    ok = dict(p_trunk=[0, 1.3, 0], p_ankle_left=[0, 0.08, 0], p_foot_com_right=[0, 0.1, 0], q8=initial_joint_angles())
    assert failure_reason(**ok) is None
    assert "trunk" in failure_reason(**{**ok, "p_trunk": [0, 1.0, 0]})
    assert "left ankle" in failure_reason(**{**ok, "p_ankle_left": [0, 0.7, 0]})
    assert "right foot" in failure_reason(**{**ok, "p_foot_com_right": [0, 0.71, 0]})
    q = initial_joint_angles()
    q[joint_index("right", "knee")] = 196 * DEG
    assert "right knee" in failure_reason(**{**ok, "q8": q})
    q[joint_index("right", "knee")] = 194 * DEG
    q[joint_index("left", "knee")] = 4 * DEG
    assert "left knee" in failure_reason(**{**ok, "q8": q})


# --------------------------------------------------------------------------------------
# Fixed trunk
# --------------------------------------------------------------------------------------
def test_fixed_trunk(fixed):
    body, _, _, pc = fixed
    assert body.plant.num_positions() == 8 and body.plant.num_velocities() == 8
    assert body.ground_geometry is None
    body.set_joint_state(pc, NEUTRAL_JOINT_ANGLES)
    np.testing.assert_allclose(body.trunk_position(pc), [0, 1.5, 0], atol=1e-12)
    assert body.contact_point_positions(pc)[..., 1].min() == pytest.approx(0.15, abs=1e-12)
    with pytest.raises(RuntimeError):
        body.set_trunk_state(pc, [0, 1, 0])


# --------------------------------------------------------------------------------------
# Contact (MODEL_SPEC §2.7)
# --------------------------------------------------------------------------------------
#: every contact solver walker knows; those the installed Drake lacks (TAMSI after 1.51) are skipped
CONTACT_SOLVERS = [pytest.param(s, marks=pytest.mark.skipif(s not in available_contact_solvers(),
                                                            reason=f"Drake {drake_version()} has no {s}"))
                   for s in ("tamsi", "sap", "similar", "lagged")]


def test_default_contact_solver_exists_and_a_missing_one_is_a_clear_error():
    """The default solver is one the installed Drake has; asking for one it lacks names the
    field, the value, the solvers it has and its version (issue 9)."""
    have = available_contact_solvers()
    assert DEFAULT_CONTACT_SOLVER in have and "sap" in have
    if "tamsi" not in have:
        with pytest.raises(ScenarioError, match=r"contact_solver = 'tamsi' is not available in the installed Drake "
                                                r"\d+\.\d+.*: choose one of " + ", ".join(have)):
            load_scenario(WalkScenario, None, ["contact_solver=tamsi"])
    with pytest.raises(ScenarioError, match=r"contact_approximation = 'tamsy' is not available .* \(walker knows tamsi"):
        add_body(DiagramBuilder(), contact_approximation="tamsy")
    with pytest.raises(ScenarioError, match=r"contact_solver = 'tamsy' is not allowed: choose one of tamsi, sap"):
        load_scenario(WalkScenario, None, ["contact_solver=tamsy"])


@pytest.mark.parametrize("approximation", CONTACT_SOLVERS)
def test_passive_drop_lands_on_ground(approximation):
    """Neutral pose, soles 2 cm up, zero joint torques, 0.5 s: the feet land and stay on
    the ground (the legs fold, so by 0.5 s the load on the spheres is small)."""
    body, diagram, context, pc = _build(contact_approximation=approximation)
    body.set_joint_state(pc, NEUTRAL_JOINT_ANGLES)
    body.set_trunk_state(pc, [0, 0.35 + 0.92 + 0.08 + 0.02, 0])
    sim = Simulator(diagram, context)
    sim.AdvanceTo(0.05)
    assert body.contact_point_positions(pc)[..., 1].min() > 0.005  # still falling
    sim.AdvanceTo(0.5)
    y = body.contact_point_positions(pc)[..., 1]
    assert np.all(y > -2e-3) and np.all(y < 2e-3), y
    assert body.trunk_position(pc)[1] < 1.3  # it did collapse onto the feet


def _balanced_stance(body, pc):
    """Locked joints, body leaning forward by theta about flat feet (ankles dorsiflexed by
    theta) so the whole-body COM is above the centre of the 8 contact points, soles at y=0."""
    plant = body.plant

    def place(theta):
        q = NEUTRAL_JOINT_ANGLES.copy()
        q[[3, 7]] -= theta
        body.set_joint_state(pc, q)
        body.set_trunk_state(pc, [0, 1.5, 0], RotationMatrix.MakeZRotation(-theta))
        lift = body.contact_point_positions(pc)[..., 1].min()
        body.set_trunk_state(pc, [0, 1.5 - lift, 0], RotationMatrix.MakeZRotation(-theta))
        com = world_to_model(plant.CalcCenterOfMassPositionInWorld(pc))
        return com[0] - body.contact_point_positions(pc)[..., 0].mean()

    a, b = 0.0, 0.1
    fa, fb = place(a), place(b)
    for _ in range(8):  # secant
        if abs(fb) < 1e-12:
            break
        a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
        fb = place(b)
    assert abs(fb) < 1e-9
    for j in body.joints:
        j.Lock(pc)


@pytest.mark.parametrize("approximation", CONTACT_SOLVERS)
def test_static_stance_penetration(approximation):
    """Balanced rigid stance on 8 spheres: delta = m g / (8 k) with the pair stiffness
    k = 58,860 N/m (checks the 2 k per side series combination, MODEL_SPEC §2.7)."""
    body, diagram, context, pc = _build(contact_approximation=approximation)
    _balanced_stance(body, pc)
    Simulator(diagram, context).AdvanceTo(0.3)
    k = raw()["contact"]["normal"]["stiffness_N_per_m"]
    delta = 80.008 * 9.81 / (8 * k)
    r = BODY["foot"]["contact_sphere"]["radius_m"]  # sphere centre = surface + r
    np.testing.assert_allclose(body.contact_point_positions(pc)[..., 1], r - delta, rtol=1e-3)
