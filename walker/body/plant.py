"""The body: MultibodyPlant + SceneGraph + ground contact (MODEL_SPEC §2).

Frames
------
MODEL_SPEC writes everything in a y-up MODEL world ``M`` (x forward, y up, z right;
§2.1). Drake's world ``W`` is z-up. A fixed rotation ``R_WM = Rx(+pi/2)`` maps model
coordinates to Drake world coordinates (x forward, y left, z up); :func:`model_to_world`
and :func:`world_to_model` apply it. Every public helper here takes and returns MODEL
coordinates, so the spec's formulas are used as written.

Joint coordinates equal the Geyer angles (§2.3, see :mod:`walker.body.sdf_gen`), so an 8-vector
of Geyer joint torques is copied, unchanged, into the plant's ``applied_generalized_force``
(:meth:`Body.joint_torque_to_generalized_force`). The plant has no actuators.

Blocks and helpers
------------------
* :func:`add_body` -- the simulated plant (floating or fixed trunk, ground, contact);
* :func:`make_controller_plant` -- a separate contact-free floating plant for the internal
  model's inverse dynamics (§6.5), same SDF, same 8-joint index maps;
* :class:`JointLimits` / :func:`joint_limit_torque` -- the soft joint stops of §2.5;
* :func:`failure_reason` -- the simulation-stop conditions of §2.8.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib import metadata

import numpy as np
from numba import njit
from pydrake.geometry import (
    Box,
    GeometryId,
    HalfSpace,
    ProximityProperties,
    AddContactMaterial,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    DiscreteContactApproximation,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import Frame, ModelInstanceIndex, RigidBody
from pydrake.systems.framework import BasicVector, Context, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain

from ..model.params import (
    JOINTS,
    LEGS,
    N_JOINTS,
    JointLimitConstants,
    joint_limits,
    raw,
)
from ..model.names import CONTACT_SOLVERS  # noqa: F401  (re-exported: walker.body.plant.CONTACT_SOLVERS)
from ..model.scenario import ScenarioError
from .obstacles import filter_limb_boxes, register_obstacles
from .sdf_gen import CONTACT_POINTS, contact_properties, trunk_spatial_inertia, walker_sdf

#: The default contact solver: SAP, the one whose contact law is the spec's linear spring-damper
#: (b = k tau, MODEL_SPEC §2.7; see :mod:`walker.sdf_gen`), present in every Drake walker supports.
#: Chosen on walks of the default parameter set on Drake 1.51.1 and 1.58.0 (README, "Contact solver"):
#: SAP and "similar" each walk 100 s on one version and fall after 50-70 s on the other, "lagged"
#: falls on both; the tie goes to the spec's contact law.
DEFAULT_CONTACT_SOLVER = "sap"


def drake_version() -> str:
    """The installed Drake's version (``"1.51.1"``), or ``"unknown"``."""
    try:
        return metadata.version("drake")
    except metadata.PackageNotFoundError:
        return "unknown"


def available_contact_solvers() -> tuple[str, ...]:
    """The names of :data:`CONTACT_SOLVERS` that the installed Drake offers (its
    ``DiscreteContactApproximation`` members ``kTamsi``, ``kSap``, …)."""
    members = {m.lower() for m in DiscreteContactApproximation.__members__}
    return tuple(s for s in CONTACT_SOLVERS if "k" + s in members)


def check_contact_solver(value: str, key: str = "contact_solver") -> str:
    """``value`` if the installed Drake has that solver, else a :class:`walker.model.scenario.ScenarioError`
    naming ``key``, the value, the solvers this Drake has and its version."""
    have = available_contact_solvers()
    if value not in have:
        known = "" if value in CONTACT_SOLVERS else f" (walker knows {', '.join(CONTACT_SOLVERS)})"
        raise ScenarioError(f"{key} = {value!r} is not available in the installed Drake {drake_version()}: "
                            f"choose one of {', '.join(have)}{known}")
    return value


#: Model world (y up) -> Drake world (z up): ``p_W = R_WM p_M`` (MODEL_SPEC §2.1).
R_WM = RotationMatrix.MakeXRotation(np.pi / 2)
_R_WM = R_WM.matrix()

#: Neutral Geyer angles per leg (MODEL_SPEC §2.2): leg straight down, foot flat.
NEUTRAL_LEG_ANGLES = np.array([np.pi, 0.0, np.pi, np.pi / 2])
NEUTRAL_JOINT_ANGLES = np.concatenate([NEUTRAL_LEG_ANGLES, NEUTRAL_LEG_ANGLES])

#: Name of the welded body that carries the trunk's mass and inertia (see sdf_gen).
TRUNK_INERTIA_BODY = "trunk_inertia"

#: Ground brick in Drake axes (x, y, z) [m]: the spec's 400 × 0.1 × 400 (model x, y, z).
GROUND_BRICK = tuple(float(v) for v in np.asarray(raw()["contact"]["ground_brick_m"])[[0, 2, 1]])

_GRAVITY_MODEL = np.asarray(raw()["body"]["world"]["gravity_m_s2"], dtype=float)


def model_to_world(vec) -> np.ndarray:
    """Model-frame vector(s) ``(..., 3)`` -> Drake-world vector(s): ``R_WM v``."""
    return np.asarray(vec, dtype=float) @ _R_WM.T


def world_to_model(vec) -> np.ndarray:
    """Drake-world vector(s) ``(..., 3)`` -> model-frame vector(s): ``R_WMᵀ v``."""
    return np.asarray(vec, dtype=float) @ _R_WM


def trunk_pose_in_world(p_model, R_model: RotationMatrix | None = None) -> RigidTransform:
    """``X_WT`` of a trunk at model position ``p_model`` [m] with model-axes orientation
    ``R_model = R_MT`` (default upright)."""
    R_MT = RotationMatrix() if R_model is None else R_model
    return RigidTransform(R_WM @ R_MT, model_to_world(p_model))


# --------------------------------------------------------------------------------------
# Kinematic points of interest (foot frame), MODEL_SPEC §2.3 / §2.8
# --------------------------------------------------------------------------------------
_FOOT = raw()["body"]["foot"]
#: Sphere centres in the foot frame (4×3): heel −z, heel +z, ball −z, ball +z.
FOOT_CONTACT_POINTS = np.array([_FOOT["contact_points_in_frame_m"][k] for k in CONTACT_POINTS], dtype=float)
#: Foot COM in the foot frame, as the Simscape stop sensor sees it (§2.2, §2.8).
FOOT_COM = np.asarray(_FOOT["com_in_frame_m"], dtype=float)


@dataclass
class BodyKinematics:
    """Model-frame kinematics of the walker (all MODEL coordinates, metres, m/s, rad/s).

    ``p_hip``, ``p_ankle``, ``p_foot_com`` are 2×3 (row 0 left, row 1 right);
    ``p_contact`` is 2×4×3 (leg, point in :data:`walker.body.sdf_gen.CONTACT_POINTS` order).
    ``R_trunk`` is the trunk orientation ``R_MT``; ``w_trunk`` is expressed in model axes.
    """

    p_trunk: np.ndarray
    R_trunk: np.ndarray
    v_trunk: np.ndarray
    w_trunk: np.ndarray
    p_hip: np.ndarray
    p_ankle: np.ndarray
    p_contact: np.ndarray
    p_foot_com: np.ndarray


@dataclass
class Body:
    """Handles to the walker inside a ``MultibodyPlant``.

    Attributes:
        plant, scene_graph: the plant (and its scene graph; ``None`` for the controller plant).
        model_instance: the walker's model instance.
        fixed_trunk: trunk welded to the world (8 DoF) or floating (6 + 8 DoF).
        q_joint_index, v_joint_index: int arrays (8) -- where the 8 Geyer joints
            ``[L HP, L HR, L K, L A, R HP, R HR, R K, R A]`` sit in the plant's q and v.
        joints: the 8 revolute joints in that order.
        trunk: the trunk body (frame = trunk COM).
        thigh_frames / shank_frames / foot_frames: per leg; their origins are the hip /
            knee / ankle joint centres.
        contact_geometries: per leg, the 4 collision-sphere ids (CONTACT_POINTS order).
        ground_geometry: the ground brick id (or ``None``).
    """

    plant: MultibodyPlant
    scene_graph: SceneGraph | None
    model_instance: ModelInstanceIndex
    fixed_trunk: bool
    q_joint_index: np.ndarray
    v_joint_index: np.ndarray
    joints: tuple
    trunk: RigidBody
    thigh_frames: dict
    shank_frames: dict
    foot_frames: dict
    contact_geometries: dict = field(default_factory=dict)
    ground_geometry: GeometryId | None = None
    #: obstacle boxes (:mod:`walker.body.obstacles`): their geometry ids, and the feet/shank boxes
    #: that collide with them (``{"left_foot": id, ...}``); empty without obstacles
    obstacle_geometries: tuple = ()
    limb_geometries: dict = field(default_factory=dict)

    # ---- index maps as systems ------------------------------------------------------
    @property
    def num_plant_states(self) -> int:
        return self.plant.num_positions() + self.plant.num_velocities()

    def joint_state_matrix(self) -> np.ndarray:
        """16×(nq+nv) selection ``[q8; qd8] = D x_plant``."""
        nq, nv = self.plant.num_positions(), self.plant.num_velocities()
        D = np.zeros((2 * N_JOINTS, nq + nv))
        D[np.arange(N_JOINTS), self.q_joint_index] = 1.0
        D[N_JOINTS + np.arange(N_JOINTS), nq + self.v_joint_index] = 1.0
        return D

    def joint_torque_matrix(self) -> np.ndarray:
        """nv×8 map ``tau_generalized = B tau8`` (identity on the joint slots, §2.4)."""
        B = np.zeros((self.plant.num_velocities(), N_JOINTS))
        B[self.v_joint_index, np.arange(N_JOINTS)] = 1.0
        return B

    def joint_state_selector(self) -> MatrixGain:
        """C++ ``MatrixGain``: plant ``state`` (nq+nv) -> ``[q8, qd8]`` (16)."""
        return MatrixGain(self.joint_state_matrix())

    def joint_torque_to_generalized_force(self) -> MatrixGain:
        """C++ ``MatrixGain``: 8 Geyer joint torques [N m] -> ``applied_generalized_force`` (nv)."""
        return MatrixGain(self.joint_torque_matrix())

    # ---- state setters -------------------------------------------------------------
    def set_joint_state(self, plant_context: Context, q8, qd8=None) -> None:
        """Set the 8 joint angles [rad] (Geyer) and rates [rad/s] (default 0)."""
        q = self.plant.GetPositions(plant_context).copy()
        q[self.q_joint_index] = np.asarray(q8, dtype=float)
        self.plant.SetPositions(plant_context, q)
        v = self.plant.GetVelocities(plant_context).copy()
        v[self.v_joint_index] = 0.0 if qd8 is None else np.asarray(qd8, dtype=float)
        self.plant.SetVelocities(plant_context, v)

    def get_joint_state(self, plant_context: Context) -> tuple[np.ndarray, np.ndarray]:
        """``(q8, qd8)`` of the plant."""
        return (
            self.plant.GetPositions(plant_context)[self.q_joint_index],
            self.plant.GetVelocities(plant_context)[self.v_joint_index],
        )

    def set_trunk_state(
        self,
        plant_context: Context,
        p_model,
        R_model: RotationMatrix | None = None,
        v_model=(0.0, 0.0, 0.0),
        w_model=(0.0, 0.0, 0.0),
    ) -> None:
        """Set the floating trunk: COM position [m], orientation ``R_MT`` (model axes),
        COM velocity [m/s] and angular velocity [rad/s], both in model-world axes."""
        if self.fixed_trunk:
            raise RuntimeError("set_trunk_state: the trunk is welded to the world")
        # The trunk's floating joint goes from the world frame to the trunk body frame.
        self.plant.SetFreeBodyPose(plant_context, self.trunk, X_JpJc=trunk_pose_in_world(p_model, R_model))
        V_WT = SpatialVelocity(w=model_to_world(w_model), v=model_to_world(v_model))
        self.plant.SetFreeBodySpatialVelocity(plant_context, self.trunk, V_JpJc=V_WT)

    # ---- kinematics (model frame) -------------------------------------------------------
    def _origin_model(self, plant_context: Context, frame: Frame) -> np.ndarray:
        return world_to_model(frame.CalcPoseInWorld(plant_context).translation())

    def _points_model(self, plant_context: Context, frame: Frame, p_F: np.ndarray) -> np.ndarray:
        p_W = self.plant.CalcPointsPositions(
            plant_context, frame, np.asarray(p_F, dtype=float).T, self.plant.world_frame()
        )
        return world_to_model(p_W.T)

    def trunk_position(self, plant_context: Context) -> np.ndarray:
        """Trunk-COM position [m], model frame."""
        return self._origin_model(plant_context, self.trunk.body_frame())

    def hip_positions(self, plant_context: Context) -> np.ndarray:
        """2×3 hip-joint centres [left; right] [m], model frame."""
        return np.array([self._origin_model(plant_context, self.thigh_frames[leg]) for leg in LEGS])

    def knee_positions(self, plant_context: Context) -> np.ndarray:
        """2×3 knee-joint centres [left; right] [m], model frame."""
        return np.array([self._origin_model(plant_context, self.shank_frames[leg]) for leg in LEGS])

    def ankle_positions(self, plant_context: Context) -> np.ndarray:
        """2×3 ankle-joint centres [left; right] [m], model frame."""
        return np.array([self._origin_model(plant_context, self.foot_frames[leg]) for leg in LEGS])

    def contact_point_positions(self, plant_context: Context) -> np.ndarray:
        """2×4×3 contact-sphere centres (leg, CONTACT_POINTS order) [m], model frame."""
        return np.array(
            [self._points_model(plant_context, self.foot_frames[leg], FOOT_CONTACT_POINTS) for leg in LEGS]
        )

    def foot_com_positions(self, plant_context: Context) -> np.ndarray:
        """2×3 foot COMs (spec point ``[0.02, -0.01, 0]``, without the spheres) [m]."""
        return np.array(
            [self._points_model(plant_context, self.foot_frames[leg], FOOT_COM[None])[0] for leg in LEGS]
        )

    def forward_kinematics(self, plant_context: Context) -> BodyKinematics:
        """Everything the vestibular sensors and the stop conditions read (§2.8, §2.10)."""
        X_WT = self.trunk.EvalPoseInWorld(plant_context)
        V_WT = self.trunk.EvalSpatialVelocityInWorld(plant_context)
        return BodyKinematics(
            p_trunk=world_to_model(X_WT.translation()),
            R_trunk=_R_WM.T @ X_WT.rotation().matrix(),
            v_trunk=world_to_model(V_WT.translational()),
            w_trunk=world_to_model(V_WT.rotational()),
            p_hip=self.hip_positions(plant_context),
            p_ankle=self.ankle_positions(plant_context),
            p_contact=self.contact_point_positions(plant_context),
            p_foot_com=self.foot_com_positions(plant_context),
        )

    def chain_constants(self) -> tuple:
        """The fixed joint geometry that :func:`walker.body.kinematics.chain_kinematics` needs (floating
        trunk only): ``(iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)`` (see there), read
        from this plant so that the compiled kinematics equal Drake's."""
        if self.fixed_trunk:
            raise RuntimeError("chain_constants: the compiled kinematics are for the floating trunk")
        return chain_constants(self.plant, self.joints, self.trunk)

    def failure_reason(self, plant_context: Context) -> str | None:
        """:func:`failure_reason` evaluated on this plant's state (§2.8)."""
        q8, _ = self.get_joint_state(plant_context)
        return failure_reason(
            self.trunk_position(plant_context),
            self.ankle_positions(plant_context)[0],
            self.foot_com_positions(plant_context)[1],
            q8,
        )


def chain_constants(plant: MultibodyPlant, joints, trunk: RigidBody) -> tuple:
    """:meth:`Body.chain_constants` for the 8 revolute ``joints`` (Geyer order) of ``plant``."""
    nq = plant.num_positions()
    R_PF, p_PF, axes, R_MB, p_MB = (np.zeros((8, 3, 3)), np.zeros((8, 3)), np.zeros((8, 3)),
                                     np.zeros((8, 3, 3)), np.zeros((8, 3)))
    for k, jt in enumerate(joints):
        X_PF = jt.frame_on_parent().GetFixedPoseInBodyFrame()
        X_MB = jt.frame_on_child().GetFixedPoseInBodyFrame().inverse()
        R_PF[k], p_PF[k] = X_PF.rotation().matrix(), X_PF.translation()
        R_MB[k], p_MB[k] = X_MB.rotation().matrix(), X_MB.translation()
        axes[k] = jt.revolute_axis()
    # each leg must be the serial chain trunk -> hip -> thigh -> shank -> foot
    for leg in range(2):
        parent = trunk
        for j in range(4):
            jt = joints[4 * leg + j]
            if jt.parent_body().index() != parent.index():
                raise RuntimeError(f"{jt.name()}: parent {jt.parent_body().name()} breaks the serial leg chain")
            parent = jt.child_body()
    return (int(trunk.floating_positions_start()), int(nq + trunk.floating_velocities_start_in_v()),
            np.array([jt.position_start() for jt in joints], np.int64), R_PF, p_PF, axes, R_MB, p_MB)


# --------------------------------------------------------------------------------------
# Plant construction
# --------------------------------------------------------------------------------------
def add_trunk_inertia(plant: MultibodyPlant, model_instance: ModelInstanceIndex) -> RigidBody:
    """Weld the trunk's mass/inertia (§2.2) to the (massless) SDF trunk link.

    ``diag(4, 1, 2.5)`` kg m² is not a physically valid inertia (see :mod:`walker.body.sdf_gen`);
    Drake's dynamics accept it (the spatial inertia is positive definite) but its parser
    does not, hence this programmatic body with ``skip_validity_check``.
    """
    body = plant.AddRigidBody(TRUNK_INERTIA_BODY, model_instance, trunk_spatial_inertia())
    plant.WeldFrames(plant.GetFrameByName("trunk", model_instance), body.body_frame(), RigidTransform())
    return body


def _parse_walker(plant: MultibodyPlant, fold_sphere_mass: bool = True) -> ModelInstanceIndex:
    sdf = walker_sdf(fold_sphere_mass=fold_sphere_mass)
    (model_instance,) = Parser(plant).AddModelsFromString(sdf, "sdf")
    add_trunk_inertia(plant, model_instance)
    for leg in LEGS:
        for j, q0 in zip(JOINTS, NEUTRAL_LEG_ANGLES):
            plant.GetJointByName(f"{leg}_{j}", model_instance).set_default_angle(q0)
    plant.mutable_gravity_field().set_gravity_vector(model_to_world(_GRAVITY_MODEL))
    return model_instance


def _make_body(plant, scene_graph, model_instance, fixed_trunk) -> Body:
    joints = tuple(plant.GetJointByName(f"{leg}_{j}", model_instance) for leg in LEGS for j in JOINTS)
    return Body(
        plant=plant,
        scene_graph=scene_graph,
        model_instance=model_instance,
        fixed_trunk=fixed_trunk,
        q_joint_index=np.array([jt.position_start() for jt in joints], dtype=int),
        v_joint_index=np.array([jt.velocity_start() for jt in joints], dtype=int),
        joints=joints,
        trunk=plant.GetBodyByName("trunk", model_instance),
        thigh_frames={leg: plant.GetFrameByName(f"{leg}_thigh", model_instance) for leg in LEGS},
        shank_frames={leg: plant.GetFrameByName(f"{leg}_shank", model_instance) for leg in LEGS},
        foot_frames={leg: plant.GetFrameByName(f"{leg}_foot", model_instance) for leg in LEGS},
    )


class _RigidHalfSpaceNote(logging.Filter):
    """Drops SceneGraph's note that a rigid half-space takes no part in *deformable* contact (Drake
    ≥ 1.58 logs it for every ground half-space); the walker has no deformable bodies."""

    def filter(self, record) -> bool:
        return "half spaces are not currently supported for deformable contact" not in record.getMessage()


logging.getLogger("drake").addFilter(_RigidHalfSpaceNote())


#: allowed foot-ground friction coefficients of the ``foot_friction`` option (Drake's combination
#: 2 μ_f μ_g / (μ_f + μ_g) with the foot's μ_f = 0.8 reaches at most 1.6)
FOOT_FRICTION_RANGE = (0.1, 1.5)


def ground_friction_for(mu_pair: float, mu_foot: float) -> float:
    r"""The ground's friction coefficient that makes Drake's pair value ``mu_pair``.

    Drake combines the two geometries' coefficients as :math:`\mu = 2\mu_f\mu_g/(\mu_f+\mu_g)`, so
    :math:`\mu_g = \mu\,\mu_f/(2\mu_f - \mu)` (needs μ < 2 μ_f)."""
    lo, hi = FOOT_FRICTION_RANGE
    if not lo <= mu_pair <= hi or mu_pair >= 2.0 * mu_foot:
        raise ValueError(f"foot_friction = {mu_pair} is out of range: allowed [{lo}, {hi}] (and < 2 x the foot's {mu_foot})")
    return mu_pair * mu_foot / (2.0 * mu_foot - mu_pair)


def ground_proximity_properties(foot_friction: float | None = None) -> ProximityProperties:
    """Ground side of the point contact (§2.7): same per-side values as the spheres.

    ``foot_friction`` (an option, not the spec: None = as built, μ_s 0.9 / μ_d 0.8 on both sides, so
    the pair's 0.8 in Drake's discrete solvers, which use μ_d only): the ground's static and dynamic
    coefficients are set to :func:`ground_friction_for` so that the foot-ground pair has this μ
    (e.g. 0.9 = the spec's static peak μ_s as the only coefficient)."""
    c = contact_properties(sphere=False)
    props = ProximityProperties()
    if foot_friction is None:
        friction = CoulombFriction(c["mu_static"], c["mu_dynamic"])
    else:
        g_s = ground_friction_for(float(foot_friction), c["mu_static"])
        g_d = ground_friction_for(float(foot_friction), c["mu_dynamic"])
        friction = CoulombFriction(max(g_s, g_d), g_d)
    AddContactMaterial(
        dissipation=c["hunt_crossley_dissipation"],
        point_stiffness=c["point_contact_stiffness"],
        friction=friction,
        properties=props,
    )
    props.AddProperty("material", "relaxation_time", c["relaxation_time"])
    return props


def add_body(
    builder: DiagramBuilder,
    *,
    time_step: float = 1e-3,
    fixed_trunk: bool = False,
    trunk_position_model=(0.0, 1.5, 0.0),
    ground: bool | None = None,
    contact_approximation: str = DEFAULT_CONTACT_SOLVER,
    stiction_tolerance: float | None = None,
    ground_shape: str = "half_space",
    obstacles=(),
    foot_friction: float | None = None,
) -> Body:
    """Add the walker plant and scene graph to ``builder`` (MODEL_SPEC §2).

    Args:
        builder: the diagram builder.
        time_step: plant period [s]; 0 gives a continuous plant.
        fixed_trunk: weld the trunk, upright, at ``trunk_position_model`` (fixed-trunk model);
            otherwise a free trunk whose default pose is upright there.
        trunk_position_model: trunk-COM position [m] in the model world (y up). The default
            1.5 m keeps straight hanging legs (sole at 0.15 m) clear of the ground.
        ground: add the ground (surface at model y = 0); default: not fixed_trunk.
        ground_shape: ``"half_space"`` (default): a ground without an edge; ``"brick"``: the
            spec's 400 × 0.1 × 400 m brick (§2.1), whose edge ends a walk after ~160 s. Both give
            the same point contact (the spheres only touch the top face).
        contact_approximation: Drake discrete contact approximation, one of
            :func:`available_contact_solvers` ("tamsi" only where Drake still has it, ≤ 1.51;
            default :data:`DEFAULT_CONTACT_SOLVER`). SAP uses the relaxation time (exact spec
            damping), TAMSI and similar/lagged the Hunt–Crossley dissipation (see
            :mod:`walker.body.sdf_gen`). Without contact (fixed trunk) all four give the same
            motion (to 3e-13 rad over 2 s of the centre-out study on Drake 1.51.1).
        stiction_tolerance: TAMSI's friction regularisation [m/s]; default the spec's
            critical velocity v_c = 0.01 m/s (§2.7).
        obstacles: :class:`walker.body.obstacles.ObstacleBox` es welded to the world; with any,
            the feet and shanks get collision boxes that touch only the obstacles
            (:func:`walker.body.obstacles.register_obstacles`). None by default (as built).
        foot_friction: the foot-ground friction coefficient of Drake's discrete solvers (an option
            beyond the spec, :func:`ground_proximity_properties`); None = as built (μ_d = 0.8).

    Returns:
        :class:`Body`. Point contact, gravity 9.81 m/s² along model −y (Drake −z),
        ``use_sampled_output_ports=False``; the plant is finalized, has no actuators,
        and its ``applied_generalized_force`` port is left for the caller.
    """
    if ground is None:
        ground = not fixed_trunk
    if stiction_tolerance is None:
        stiction_tolerance = float(raw()["contact"]["friction"]["critical_velocity_m_s"])
    check_contact_solver(contact_approximation, "contact_approximation")
    config = MultibodyPlantConfig(
        time_step=time_step,
        contact_model="point",
        discrete_contact_approximation=contact_approximation,
        stiction_tolerance=stiction_tolerance,
        use_sampled_output_ports=False,
    )
    plant, scene_graph = AddMultibodyPlant(config, builder)
    model_instance = _parse_walker(plant)
    trunk = plant.GetBodyByName("trunk", model_instance)
    X_WT = trunk_pose_in_world(trunk_position_model)
    if fixed_trunk:
        plant.WeldFrames(plant.world_frame(), trunk.body_frame(), X_WT)
    else:
        plant.SetDefaultFloatingBaseBodyPose(trunk, X_WT)

    ground_id = None
    if ground:
        world = plant.world_body()
        # The spec's ground brick (400 × 0.1 × 400 m, surface at model y = 0, §2.1), or a half-space
        # with the same top surface and contact properties: no edge, so walks of any length.
        if ground_shape == "brick":
            shape, X_WG = Box(*GROUND_BRICK), RigidTransform([0, 0, -GROUND_BRICK[2] / 2])
        elif ground_shape == "half_space":
            shape, X_WG = HalfSpace(), RigidTransform()
        else:
            raise ValueError(f"ground_shape must be 'half_space' or 'brick', got {ground_shape!r}")
        ground_id = plant.RegisterCollisionGeometry(world, X_WG, shape, "ground", ground_proximity_properties(foot_friction))
        plant.RegisterVisualGeometry(
            world, RigidTransform([0, 0, -0.05]), Box(20.0, 20.0, 0.1), "ground_visual",
            np.array([0.75, 0.75, 0.7, 1.0]),
        )
    obstacle_ids, limb_ids = (), {}
    if obstacles:
        obstacle_ids, limb_ids = register_obstacles(plant, model_instance, list(obstacles), ground_proximity_properties())
    plant.Finalize()

    body = _make_body(plant, scene_graph, model_instance, fixed_trunk)
    body.ground_geometry = ground_id
    inspector = scene_graph.model_inspector()
    for leg in LEGS:
        frame_id = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(f"{leg}_foot", model_instance).index())
        by_name = {inspector.GetName(g).split("::")[-1]: g for g in inspector.GetGeometries(frame_id)}
        body.contact_geometries[leg] = tuple(by_name[f"{leg}_{p}"] for p in CONTACT_POINTS)
    if obstacles:
        filter_limb_boxes(scene_graph, limb_ids, [ground_id] + [g for ids in body.contact_geometries.values() for g in ids])
        body.obstacle_geometries, body.limb_geometries = tuple(obstacle_ids), dict(limb_ids)
    return body


def make_controller_plant(
    time_step: float = 0.0, *, fold_sphere_mass: bool = False
) -> tuple[MultibodyPlant, Body]:
    """A separate floating-base plant for the internal model's inverse dynamics (§6.5).

    Same SDF (:func:`walker.body.sdf_gen.walker_sdf`) and 8-joint index maps as :func:`add_body`;
    no scene graph, no ground, no contact; continuous by default. The feet are 1.25 kg as in
    ``model_14dof`` (the 1-g contact spheres exist only in the plant; ``fold_sphere_mass=True``
    gives exactly the simulated plant's inertias). Gravity is set (Drake −z); remember that
    ``CalcInverseDynamics`` includes gravity only through a ``MultibodyForces`` filled by
    ``CalcForceElementsContribution``. Note that MODEL_SPEC §6.5's ``model_14dof`` differs
    from the plant (mirrored left hip roll, trunk COM 5 cm lower, ...); this is the plant's
    own geometry, the mismatches are for the internal-model block to apply.

    Returns:
        ``(plant, body)`` where ``body.scene_graph is None``.
    """
    plant = MultibodyPlant(time_step)
    model_instance = _parse_walker(plant, fold_sphere_mass)
    plant.Finalize()
    return plant, _make_body(plant, None, model_instance, fixed_trunk=False)


# --------------------------------------------------------------------------------------
# Soft joint limits, MODEL_SPEC §2.5
# --------------------------------------------------------------------------------------
def joint_limit_torque(q8, qd8, limits: JointLimitConstants | None = None) -> np.ndarray:
    r"""Soft joint-stop torques [N m] of MODEL_SPEC §2.5 (Geyer & Herr 2010).

    .. math::
        \tau = -k (q - q_{max}) (1 + \dot q/\omega_{max})\,[q > q_{max}]\,[1 + \dot q/\omega_{max} > 0]
               -k (q - q_{min}) (1 - \dot q/\omega_{max})\,[q < q_{min}]\,[1 - \dot q/\omega_{max} > 0]

    with ``k = 0.3 N m/deg`` and ``omega_max = 1 deg/s``; limits per joint (rad):
    hip pitch [25°, 230°], hip roll [−15°, 50°], knee [25°, 175°], ankle [70°, 130°].

    Args:
        q8: joint angles [rad], Geyer convention, 8-vector (or ``(..., 8)``).
        qd8: joint rates [rad/s].
        limits: defaults to :func:`walker.model.params.joint_limits`.
    """
    lim = joint_limits() if limits is None else limits
    return _joint_limit_kernel(np.asarray(q8, dtype=float), np.asarray(qd8, dtype=float), lim.q_min, lim.q_max, lim.k, lim.w_max)


@njit(cache=True)
def _joint_limit_kernel(q, qd, q_min, q_max, k, w_max):
    rate = qd / w_max
    over = (q > q_max) & (1.0 + rate > 0.0)
    under = (q < q_min) & (1.0 - rate > 0.0)
    return -k * (q - q_max) * (1.0 + rate) * over - k * (q - q_min) * (1.0 - rate) * under


class JointLimits(LeafSystem):
    """Soft joint stops of MODEL_SPEC §2.5 as a block (stateless, direct feedthrough).

    Input ``joint_state`` (16): ``[q8, qd8]`` [rad, rad/s], Geyer convention.
    Output ``joint_torque`` (8): :func:`joint_limit_torque` [N m], added to the muscle
    torques before the plant (§2.4).
    """

    def __init__(self, limits: JointLimitConstants | None = None):
        super().__init__()
        self._limits = joint_limits() if limits is None else limits
        self.joint_state_input = self.DeclareVectorInputPort("joint_state", 2 * N_JOINTS)
        self.joint_torque_output = self.DeclareVectorOutputPort(
            "joint_torque", N_JOINTS, self._CalcJointTorque
        )

    def _CalcJointTorque(self, context: Context, output: BasicVector) -> None:
        x = self.joint_state_input.Eval(context)
        lim = self._limits
        output.SetFromVector(_joint_limit_kernel(x[:N_JOINTS], x[N_JOINTS:], lim.q_min, lim.q_max, lim.k, lim.w_max))


# --------------------------------------------------------------------------------------
# Stop conditions, MODEL_SPEC §2.8
# --------------------------------------------------------------------------------------
_STOP = raw()["joints"]["stop_simulation"]


def failure_reason(p_trunk, p_ankle_left, p_foot_com_right, q8) -> str | None:
    """The walking model's simulation-stop conditions (MODEL_SPEC §2.8), or ``None``.

    Stop when trunk-COM height ≤ 1.0 m, left ankle height ≥ 0.7 m, right-foot COM height
    ≥ 0.7 m, or either knee outside [5°, 195°] (heights = model y [m]; the original model
    checks only these; its other joint checks are commented out).
    """
    if p_trunk[1] <= _STOP["trunk_com_height_le_m"]:
        return f"trunk height {p_trunk[1]:.3f} m below {_STOP['trunk_com_height_le_m']} m"
    if p_ankle_left[1] >= _STOP["left_ankle_height_ge_m"]:
        return f"left ankle height {p_ankle_left[1]:.3f} m above {_STOP['left_ankle_height_ge_m']} m"
    if p_foot_com_right[1] >= _STOP["right_foot_com_height_ge_m"]:
        return f"right foot COM height {p_foot_com_right[1]:.3f} m above {_STOP['right_foot_com_height_ge_m']} m"
    lo, hi = np.deg2rad(_STOP["knee_outside_deg"])
    for leg in LEGS:
        qk = float(q8[LEGS.index(leg) * len(JOINTS) + JOINTS.index("knee")])
        if not lo <= qk <= hi:
            return f"{leg} knee angle {np.rad2deg(qk):.1f} deg outside [{np.rad2deg(lo):.0f}, {np.rad2deg(hi):.0f}] deg"
    return None
