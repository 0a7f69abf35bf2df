"""Obstacles as collision geometry (issue 12, paper "Obstacle avoidance"): boxes welded to the world,
colliding with the feet and shanks, and :class:`ObstacleContactMonitor`, which reports touches from
Drake's contact results and the smallest clearance from signed distances.

Not in the original model (MODEL_SPEC §7.1: "no obstacle logic"). The walker's own collision geometry
is the 8 sole spheres of §2.7 (r = 1e-5 m); with obstacles, :func:`register_obstacles` adds to each
leg a foot box (the foot's extent of §2.3: heel x = −0.04 m to toe x = 0.16 m, sole y = −0.08 m to the
ankle, 0.10 m wide) and a shank box (0.05 × 0.46 × 0.05 m, knee to ankle), filtered against the
ground and the walker's own geometry, so that the walking contact (spheres on the ground) is exactly
the as-built one and only an obstacle can touch them. Everything uses the ground's contact material
(§2.7: per-side point stiffness 2 × 58,860 N/m, the spec's damping, μ 0.9 / 0.8), so a touch
exchanges real forces.

Axes: an :class:`ObstacleBox` is given in MODEL axes (x forward, y up, z right; §2.1); it stands on
the ground (y = 0 to ``height``), centred at ``(x, z)``, turned by ``yaw`` about the vertical
(positive = from +x toward −z, i.e. to the left, Drake's +z rotation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, CollisionFilterDeclaration, GeometrySet, ProximityProperties
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ..model.params import LEGS

#: the foot box in the foot frame (§2.3): centre and size (model-convention body axes) [m]
FOOT_BOX = ((0.06, -0.04, 0.0), (0.20, 0.08, 0.10))
#: the shank box in the shank frame (knee at the origin, ankle at y = −0.46) [m]
SHANK_BOX = ((0.0, -0.23, 0.0), (0.05, 0.46, 0.05))


@dataclass(frozen=True)
class ObstacleBox:
    """A box on the ground, welded to the world (model axes, metres, radians; module docstring)."""

    x: float
    z: float
    depth: float  # along its own forward axis (the walking direction at yaw = heading)
    height: float
    width: float  # across
    yaw: float = 0.0
    name: str = "obstacle"

    def __post_init__(self):
        for k, lo, hi in (("depth", 0.005, 5.0), ("height", 0.005, 2.0), ("width", 0.005, 5.0)):
            v = getattr(self, k)
            if not lo <= v <= hi:
                raise ValueError(f"obstacle {self.name}: {k} = {v} m is out of range: allowed [{lo}, {hi}] m")
        if not (np.isfinite(self.x) and np.isfinite(self.z) and np.isfinite(self.yaw)):
            raise ValueError(f"obstacle {self.name}: position and yaw must be finite, got x={self.x}, z={self.z}, yaw={self.yaw}")

    def pose_in_world(self) -> RigidTransform:
        """``X_WB`` of the box centre in Drake's world (x forward, y left, z up)."""
        return RigidTransform(RotationMatrix.MakeZRotation(self.yaw), [self.x, -self.z, 0.5 * self.height])

    def shape(self) -> Box:
        """The box in its own Drake axes (x depth, y width, z height)."""
        return Box(self.depth, self.width, self.height)

    def corners_model(self) -> np.ndarray:
        """The 4 footprint corners (x, z) in model axes, for plots."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        fwd, left = np.array([c, -s]), np.array([-s, -c])  # model (x, z): the box's axes
        out = [np.array([self.x, self.z]) + a * 0.5 * self.depth * fwd + b * 0.5 * self.width * left
               for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        return np.array(out)


def register_obstacles(plant, model_instance, obstacles, properties: ProximityProperties):
    """Before ``plant.Finalize()``: the obstacle boxes on the world and the limb boxes on the feet and
    shanks. Returns ``(obstacle_ids, limb_ids)`` with ``limb_ids = {"left_foot": id, ...}``."""
    world = plant.world_body()
    obstacle_ids = []
    for k, ob in enumerate(obstacles):
        X = ob.pose_in_world()
        obstacle_ids.append(plant.RegisterCollisionGeometry(world, X, ob.shape(), f"{ob.name}_{k}", properties))
        plant.RegisterVisualGeometry(world, X, ob.shape(), f"{ob.name}_{k}_visual", np.array([0.8, 0.35, 0.2, 1.0]))
    limb_ids = {}
    for leg in LEGS:
        for part, (centre, size) in (("foot", FOOT_BOX), ("shank", SHANK_BOX)):
            b = plant.GetBodyByName(f"{leg}_{part}", model_instance)
            limb_ids[f"{leg}_{part}"] = plant.RegisterCollisionGeometry(b, RigidTransform(list(centre)), Box(*size),
                                                                        f"{leg}_{part}_obstacle_box", properties)
    return obstacle_ids, limb_ids


def filter_limb_boxes(scene_graph, limb_ids: dict, other_ids) -> None:
    """After ``Finalize``: the limb boxes collide with nothing but the obstacles (not the ground, not
    the walker's spheres, not each other)."""
    limbs = GeometrySet(list(limb_ids.values()))
    rest = GeometrySet([g for g in other_ids if g is not None])
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(limbs).ExcludeBetween(limbs, rest))


class ObstacleContactMonitor(LeafSystem):
    """Touches and clearances between the walker's feet/shanks and the obstacles, every ``period``.

    Inputs: ``contact_results`` (the plant's ContactResults) and ``query`` (the SceneGraph query
    object). A periodic publish reads every point-pair contact that involves an obstacle geometry
    (the contact force magnitude |f| [N]) and the signed distance of every (limb box, obstacle)
    pair. The records are Python attributes (reset by :meth:`reset`), not context state:

    * ``touches``: ``[(t, part, |f|)]`` for every sample with a force on a limb (foot spheres count
      as the foot);
    * ``min_clearance``: ``{part: (distance [m], t)}``, the smallest signed distance seen (< 0 =
      penetration).

    :meth:`summary` condenses them (first touch time, peak force and its part).
    """

    def __init__(self, plant, obstacle_ids, limb_ids: dict, sphere_ids: dict, period: float, t_start: float = 0.0):
        super().__init__()
        self.obstacle_ids = list(obstacle_ids)
        self.limb_ids = dict(limb_ids)
        part_of = {g: name for name, g in self.limb_ids.items()}
        for leg, ids in sphere_ids.items():
            for g in ids:
                part_of[g] = f"{leg}_foot"
        self._part_of = part_of
        self._obst = set(self.obstacle_ids)
        self.t_start = float(t_start)
        self.contact_port = self.DeclareAbstractInputPort("contact_results", plant.get_contact_results_output_port().Allocate())
        self.query_port = self.DeclareAbstractInputPort("query", plant.get_geometry_query_input_port().Allocate())
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Record)
        self.reset()

    def reset(self, t_start: float | None = None) -> None:
        self.touches = []
        self.min_clearance = {}
        if t_start is not None:
            self.t_start = float(t_start)

    def _Record(self, context):
        t = context.get_time()
        if t < self.t_start:
            return
        cr = self.contact_port.Eval(context)
        for i in range(cr.num_point_pair_contacts()):
            pp = cr.point_pair_contact_info(i).point_pair()
            a, b = pp.id_A, pp.id_B
            if a in self._obst or b in self._obst:
                other = b if a in self._obst else a
                f = float(np.linalg.norm(cr.point_pair_contact_info(i).contact_force()))
                self.touches.append((t, self._part_of.get(other, "other"), f))
        q = self.query_port.Eval(context)
        for name, g in self.limb_ids.items():
            for o in self.obstacle_ids:
                d = q.ComputeSignedDistancePairClosestPoints(g, o).distance
                if name not in self.min_clearance or d < self.min_clearance[name][0]:
                    self.min_clearance[name] = (float(d), float(t))

    def summary(self) -> dict:
        """``{touched, first_touch_s, peak_force_N, peak_part, parts_touched, min_clearance_m, min_clearance_part,
        min_clearance_by_part}``."""
        touched = [r for r in self.touches if r[2] > 0.0]
        peak = max(touched, key=lambda r: r[2]) if touched else None
        mc = min(self.min_clearance.items(), key=lambda kv: kv[1][0]) if self.min_clearance else None
        return {
            "touched": bool(touched),
            "first_touch_s": touched[0][0] if touched else None,
            "peak_force_N": peak[2] if peak else 0.0,
            "peak_part": peak[1] if peak else None,
            "peak_time_s": peak[0] if peak else None,
            "parts_touched": sorted({r[1] for r in touched}),
            "min_clearance_m": mc[1][0] if mc else None,
            "min_clearance_part": mc[0] if mc else None,
            "min_clearance_by_part": {k: v[0] for k, v in self.min_clearance.items()},
        }


def add_obstacle_monitor(builder, body, period: float) -> ObstacleContactMonitor:
    """An :class:`ObstacleContactMonitor` of ``body``'s obstacles in ``builder``, wired to the plant's
    contact results and the scene graph's query port."""
    mon = builder.AddNamedSystem("obstacle_monitor", ObstacleContactMonitor(
        body.plant, body.obstacle_geometries, body.limb_geometries, body.contact_geometries, period))
    builder.Connect(body.plant.get_contact_results_output_port(), mon.contact_port)
    builder.Connect(body.scene_graph.get_query_output_port(), mon.query_port)
    return mon
