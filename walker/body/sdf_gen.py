"""SDFormat text of the 7-segment FlexibleWalker body (MODEL_SPEC §2.1–§2.3, §2.7).

Every number comes from :mod:`walker.model.params` (``raw()["body"]``, ``raw()["contact"]``).
``python -m walker.body.sdf_gen`` writes ``sdf/walker.sdf``; a test checks that the committed
file equals :func:`walker_sdf` so it cannot go stale.

Frames
------
The SDF ``__model__`` frame is the MODEL world of MODEL_SPEC §2.1 (Y up, X forward,
Z to the right, ground surface at y = 0). Its ``<pose>`` puts it into Drake's z-up
world with ``R_WM = Rx(+pi/2)`` (see :mod:`walker.body.plant`). Every segment frame is y-up
and aligned with the trunk frame at the neutral joint angles ``q = [pi, 0, pi, pi/2]``.
The trunk frame is the trunk COM (the Simscape solid's custom "CG" frame, §2.2).

Joints (the spec's "Drake recipe", §2.3), so that each joint coordinate *equals* the
Geyer angle and a positive generalized force is a positive Geyer torque:

=====================  ====================================  ==========================
joint                  parent frame (pose in parent)          axis (child = joint frame)
=====================  ====================================  ==========================
``{leg}_hip_pitch``    trunk, ``p_hip``, ``Rz(pi)``           ``-z``
``{leg}_hip_roll``     ``{leg}_hip`` (massless), identity     ``+x`` left, ``-x`` right
``{leg}_knee``         thigh, ``[0, -0.46, 0]``, ``Rz(pi)``   ``+z``
``{leg}_ankle``        shank, ``[0, -0.46, 0]``, ``Rz(pi/2)`` ``-z``
=====================  ====================================  ==========================

which gives ``R_trunk→thigh = Rz(pi - qHP) Rx(s qHR)``, ``R_thigh→shank = Rz(pi + qK)``,
``R_shank→foot = Rz(pi/2 - qA)``. Because SDF places links at zero joint angles, the
link poses below are the zero-angle poses (thigh pointing up, etc.); :func:`walker.body.plant.add_body`
sets neutral default angles.

Joints carry ``<effort>0</effort>``: Drake's parser then creates no actuator
(``plant.num_actuators() == 0``); torques enter through ``applied_generalized_force``.
No joint damping, springs or hard limits (§2.4); soft limits are a separate block (§2.5).

Contact (§2.7)
--------------
Four collision spheres per foot (radius 1e-5 m as in the spec: Drake's sphere/half-space
point contact copes with it, and the sphere centres are the spec's contact points).
Drake combines point stiffnesses in series and relaxation times by summation, so each
side (sphere here, ground in :mod:`walker.body.plant`) gets ``2 k = 117,720 N/m`` and
``tau / 2 = 0.015 s``; the pair then has ``k = 58,860 N/m`` and SAP's linear damping
``k tau = 1,765.8 N s/m`` -- exactly the spec's spring-damper. Hunt–Crossley dissipation
(used by TAMSI and the "similar"/"lagged" approximations, ignored by SAP) is
``d = tau / delta_ref`` with ``delta_ref = 3.33 mm`` the static penetration of one foot
carrying the body weight on 4 spheres (``80·9.81/4/58,860``), i.e. the HC force
``k delta (1 + d delta_dot)`` equals the spec's ``k delta + b delta_dot`` at that depth.
Friction: mu_static 0.9, mu_dynamic 0.8 on both sides (Drake's combination of equal
coefficients returns them unchanged; discrete Drake uses only mu_dynamic).
Feet do not collide with each other (Simscape only has sphere-vs-ground contacts).

Trunk inertia: the spec's ``I_com = diag(4, 1, 2.5)`` is not a physically valid rigid-body
inertia (4 > 1 + 2.5). Drake's parser warns and substitutes another inertia, so the SDF
trunk link is massless and :func:`trunk_spatial_inertia` is attached by
:func:`walker.body.plant.add_trunk_inertia` as a welded body (Drake's dynamics only need the 6×6
spatial inertia to be positive definite, which it is). A standalone consumer of
``sdf/walker.sdf`` therefore sees 26.508 kg, not 80.008 kg.

Mass: the 8 contact spheres of 1 g each (§2.2) are folded into the foot's spatial
inertia as point masses (``fold_sphere_mass=True``), so the total is the spec's 80.008 kg.
The massless ``{leg}_hip`` link (between pitch and roll) has mass 0, which Drake accepts.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from pydrake.multibody.tree import SpatialInertia, UnitInertia

from ..model.params import LEGS, raw

#: Where ``python -m walker.body.sdf_gen`` writes by default (relative to the repository).
DEFAULT_SDF_PATH = Path(__file__).resolve().parents[2] / "sdf" / "walker.sdf"

#: Contact-point names of MODEL_SPEC §2.3 (heel/ball at -z/+z), in ``raw()`` key order.
CONTACT_POINTS = ("heel_minus_z", "heel_plus_z", "ball_minus_z", "ball_plus_z")

_PI = math.pi


def _f(x: float) -> str:
    """Shortest exact text of a float (``repr``), ints without '.0' noise."""
    x = float(x)
    if x == 0.0:
        return "0"
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _vec(v) -> str:
    return " ".join(_f(x) for x in v)


def _pose(xyz=(0, 0, 0), rpy=(0, 0, 0), relative_to: str | None = None) -> str:
    rel = f' relative_to="{relative_to}"' if relative_to else ""
    return f"<pose{rel}>{_vec(xyz)} {_vec(rpy)}</pose>"


def _inertial(mass: float, com, inertia: np.ndarray) -> str:
    """``<inertial>`` with the COM pose and the 3×3 inertia tensor about the COM."""
    I = np.asarray(inertia, dtype=float)
    return (
        "<inertial>"
        f"{_pose(com)}<mass>{_f(mass)}</mass><inertia>"
        f"<ixx>{_f(I[0, 0])}</ixx><ixy>{_f(I[0, 1])}</ixy><ixz>{_f(I[0, 2])}</ixz>"
        f"<iyy>{_f(I[1, 1])}</iyy><iyz>{_f(I[1, 2])}</iyz><izz>{_f(I[2, 2])}</izz>"
        "</inertia></inertial>"
    )


def _material(rgba) -> str:
    return f"<material><diffuse>{_vec(rgba)}</diffuse><ambient>{_vec(rgba)}</ambient></material>"


def _visual(name: str, geometry: str, xyz, rgba, rpy=(0, 0, 0)) -> str:
    return (
        f'<visual name="{name}">{_pose(xyz, rpy)}<geometry>{geometry}</geometry>'
        f"{_material(rgba)}</visual>"
    )


def _box(size) -> str:
    return f"<box><size>{_vec(size)}</size></box>"


def _sphere(r: float) -> str:
    return f"<sphere><radius>{_f(r)}</radius></sphere>"


def foot_inertia(fold_sphere_mass: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass [kg], COM [m] (foot frame) and inertia about that COM [kg m²] of one foot.

    With ``fold_sphere_mass`` the 4 contact spheres (1 g each, at the contact points,
    §2.2) are added as point masses: ``I = sum_i (I_i + m_i (|r_i|² E − r_i r_iᵀ))`` with
    ``r_i`` measured from the composite COM (parallel-axis theorem).
    """
    foot = raw()["body"]["foot"]
    m = float(foot["mass_kg"])
    c = np.array(foot["com_in_frame_m"], dtype=float)
    I = np.diag(foot["inertia_about_com_kgm2_diag_xyz"]).astype(float)
    if not fold_sphere_mass:
        return m, c, I
    ms = float(foot["contact_sphere"]["mass_kg"])
    pts = np.array([foot["contact_points_in_frame_m"][k] for k in CONTACT_POINTS], dtype=float)
    masses = np.concatenate([[m], np.full(len(pts), ms)])
    positions = np.vstack([c, pts])
    M = masses.sum()
    com = masses @ positions / M
    I_tot = I.copy()
    for mi, pi in zip(masses, positions):
        r = pi - com
        I_tot += mi * (r @ r * np.eye(3) - np.outer(r, r))
    return float(M), com, I_tot


def trunk_spatial_inertia():
    """Trunk (HAT) spatial inertia about its COM = frame origin (MODEL_SPEC §2.2).

    Built with ``skip_validity_check=True`` because ``diag(4, 1, 2.5)`` kg m² breaks the
    triangle inequality; it is what the original Simscape model uses.
    """
    tr = raw()["body"]["trunk"]
    m = float(tr["mass_kg"])
    I = np.asarray(tr["inertia_about_com_kgm2_diag_xyz"], dtype=float)
    com = np.asarray(tr["com_in_frame_m"], dtype=float)
    # Unit inertia about the frame origin = COM here (com is zero).
    G = UnitInertia(*(I / m))
    if np.any(com != 0.0):
        G = G.ShiftFromCenterOfMass(-com)
    return SpatialInertia(m, com, G, skip_validity_check=True)


def contact_properties(*, sphere: bool = True) -> dict[str, float]:
    """Drake proximity properties of one side of the foot/ground pair (§2.7).

    Returns point stiffness ``2 k`` [N/m], relaxation time ``tau/2`` [s], Hunt–Crossley
    dissipation ``tau/delta_ref`` [s/m], ``mu_static``, ``mu_dynamic``; the same for the
    spheres and the ground, so the combined pair has the spec's values.
    """
    del sphere  # identical on both sides (kept for readability at call sites)
    c = raw()["contact"]
    k = float(c["normal"]["stiffness_N_per_m"])
    tau = float(c["normal"]["damping_N_s_per_m"]) / k  # 0.03 s
    body = raw()["body"]
    weight = float(body["total_mass_kg"]) * 9.81
    delta_ref = weight / 4.0 / k  # one foot, 4 spheres [m]
    return {
        "point_contact_stiffness": 2.0 * k,
        "relaxation_time": tau / 2.0,
        "hunt_crossley_dissipation": tau / delta_ref,
        "mu_static": float(c["friction"]["mu_static"]),
        "mu_dynamic": float(c["friction"]["mu_dynamic"]),
    }


def _proximity_xml(props: dict[str, float]) -> str:
    return (
        "<drake:proximity_properties>"
        + "".join(f"<drake:{k}>{_f(v)}</drake:{k}>" for k, v in props.items())
        + "</drake:proximity_properties>"
    )


def _revolute(name: str, parent: str, child: str, axis) -> str:
    # Joint frame = child frame (SDF default); axis expressed in the joint frame.
    # <effort>0</effort>: no actuator. No damping/friction/limits (MODEL_SPEC §2.4).
    return (
        f'<joint name="{name}" type="revolute"><parent>{parent}</parent><child>{child}</child>'
        f"<axis><xyz>{_vec(axis)}</xyz>"
        "<limit><effort>0</effort></limit>"
        "<dynamics><damping>0</damping><friction>0</friction><spring_stiffness>0</spring_stiffness></dynamics>"
        "</axis></joint>"
    )


_SKIN = (0.85, 0.7, 0.55, 1)
_SHIRT = (0.25, 0.4, 0.7, 1)
_LEG = {"left": (0.8, 0.35, 0.3, 1), "right": (0.3, 0.65, 0.35, 1)}
_SHOE = (0.2, 0.2, 0.2, 1)
_MARK = (0.95, 0.85, 0.1, 1)


def walker_sdf(
    *,
    sphere_radius: float | None = None,
    fold_sphere_mass: bool = True,
    trunk_position_model=(0.0, 1.5, 0.0),
) -> str:
    """SDFormat 1.9 text of the walker body (MODEL_SPEC §2.2, §2.3, §2.7).

    Args:
        sphere_radius: contact-sphere radius [m]; default the spec's 1e-5 m.
        fold_sphere_mass: add the 1-g contact spheres to the foot inertia (§2.2).
        trunk_position_model: default trunk-COM position in the model world [m]
            (only the default pose of the free body; builders override it).

    Returns:
        The SDF text (deterministic: same numbers give the same bytes).
    """
    b = raw()["body"]
    tr, th, sh, ft = b["trunk"], b["thigh"], b["shank"], b["foot"]
    r_sphere = float(ft["contact_sphere"]["radius_m"]) if sphere_radius is None else float(sphere_radius)
    props = contact_properties(sphere=True)

    out: list[str] = []
    w = out.append
    w('<?xml version="1.0"?>')
    w("<!-- Generated by `python -m walker.body.sdf_gen` from walker/model/params.py; do not edit by hand. -->")
    w("<!-- FlexibleWalker body, MODEL_SPEC §2: model world Y up, X forward, Z right; -->")
    w("<!-- joint coordinates equal the Geyer angles (§2.3 Drake recipe). -->")
    w('<sdf version="1.9" xmlns:drake="http://drake.mit.edu">')
    w('<model name="walker">')
    w("  <!-- __model__ = MODEL world; R_WM = Rx(+pi/2) puts it into Drake's z-up world. -->")
    w(f"  {_pose((0, 0, 0), (_PI / 2, 0, 0))}")

    # --- trunk (HAT): frame = COM ---------------------------------------------------
    brick = (tr["depth_m"], tr["length_m"], tr["breadth_m"])  # x, y, z = 0.2, 0.8, 0.2
    w('  <link name="trunk">')
    w(f"    {_pose(trunk_position_model)}")
    # The trunk's mass and inertia (53.5 kg, I_com = diag(4, 1, 2.5), §2.2) violate the
    # triangle inequality (4 > 1 + 2.5), which Drake's parser rejects and replaces by a
    # guess; walker.body.plant attaches them as a welded body "trunk_inertia" instead.
    w("    <!-- massless here: 53.5 kg, I_com = diag(4, 1, 2.5) kg m^2 (MODEL_SPEC 2.2) are not a")
    w("         physically valid inertia (4 > 1 + 2.5), which Drake's parser would replace; -->")
    w("    <!-- walker.body.plant.add_trunk_inertia() welds them on as the body 'trunk_inertia'. -->")
    w(f"    {_inertial(0.0, (0, 0, 0), np.zeros((3, 3)))}")
    w(f"    {_visual('trunk_brick', _box(brick), tr['brick_geometric_centre_in_frame_m'], _SHIRT)}")
    w(f"    {_visual('head', _sphere(0.1), (0, 0.05 + 0.4 + 0.11, 0), _SKIN)}")
    w("  </link>")

    for leg in LEGS:
        s = 1.0 if leg == "left" else -1.0  # hip-roll axis sign
        p_hip = tr[f"hip_{leg}_in_frame_m"]
        col = _LEG[leg]
        # hip pitch: parent frame on the trunk at p_hip, Rz(pi); axis -z
        w(f'  <frame name="{leg}_hip_pitch_on_trunk" attached_to="trunk">'
          f"{_pose(p_hip, (0, 0, _PI), 'trunk')}</frame>")
        w(f'  <link name="{leg}_hip">')
        w(f"    {_pose(relative_to=f'{leg}_hip_pitch_on_trunk')}")
        w(f"    {_inertial(0.0, (0, 0, 0), np.zeros((3, 3)))}")
        w("  </link>")
        w(f"  {_revolute(f'{leg}_hip_pitch', 'trunk', f'{leg}_hip', (0, 0, -1))}")
        # hip roll: coincident origins, axis +x (left) / -x (right)
        L_th = th["length_m"]
        w(f'  <link name="{leg}_thigh">')
        w(f"    {_pose(relative_to=f'{leg}_hip')}")
        w(f"    {_inertial(th['mass_kg'], th['com_in_frame_m'], np.diag(th['inertia_about_com_kgm2_diag_xyz']))}")
        w(f"    {_visual(f'{leg}_thigh_box', _box((th['depth_m'], L_th, th['breadth_m'])), (0, -L_th / 2, 0), col)}")
        w(f"    {_visual(f'{leg}_hip_ball', _sphere(0.06), (0, 0, 0), col)}")
        w("  </link>")
        w(f"  {_revolute(f'{leg}_hip_roll', f'{leg}_hip', f'{leg}_thigh', (s, 0, 0))}")
        # knee: parent frame on the thigh at [0, -0.46, 0], Rz(pi); axis +z
        w(f'  <frame name="{leg}_knee_on_thigh" attached_to="{leg}_thigh">'
          f"{_pose(th['knee_in_frame_m'], (0, 0, _PI), f'{leg}_thigh')}</frame>")
        L_sh = sh["length_m"]
        w(f'  <link name="{leg}_shank">')
        w(f"    {_pose(relative_to=f'{leg}_knee_on_thigh')}")
        w(f"    {_inertial(sh['mass_kg'], sh['com_in_frame_m'], np.diag(sh['inertia_about_com_kgm2_diag_xyz']))}")
        w(f"    {_visual(f'{leg}_shank_box', _box((sh['depth_m'], L_sh, sh['breadth_m'])), (0, -L_sh / 2, 0), col)}")
        w(f"    {_visual(f'{leg}_knee_ball', _sphere(0.045), (0, 0, 0), col)}")
        w("  </link>")
        w(f"  {_revolute(f'{leg}_knee', f'{leg}_thigh', f'{leg}_shank', (0, 0, 1))}")
        # ankle: parent frame on the shank at [0, -0.46, 0], Rz(pi/2); axis -z
        w(f'  <frame name="{leg}_ankle_on_shank" attached_to="{leg}_shank">'
          f"{_pose(sh['ankle_in_frame_m'], (0, 0, _PI / 2), f'{leg}_shank')}</frame>")
        m_f, c_f, I_f = foot_inertia(fold_sphere_mass)
        # sole box from heel (x=-0.04) to ball (x=0.16), 3 cm thick, on the sole plane y=-0.08
        pts = ft["contact_points_in_frame_m"]
        x0, x1 = pts["heel_minus_z"][0], pts["ball_minus_z"][0]
        width = max(p[2] for p in pts.values()) - min(p[2] for p in pts.values())
        mid = ft["midsegment_in_frame_m"]  # [0.06, -0.065, 0]
        w(f'  <link name="{leg}_foot">')
        w(f"    {_pose(relative_to=f'{leg}_ankle_on_shank')}")
        w(f"    {_inertial(m_f, c_f, I_f)}")
        w(f"    {_visual(f'{leg}_foot_box', _box((x1 - x0, ft['depth_m'], width)), mid, _SHOE)}")
        w(f"    {_visual(f'{leg}_ankle_ball', _sphere(0.03), (0, 0, 0), col)}")
        w(f"    {_visual(f'{leg}_heel_post', _box((0.04, -pts['heel_minus_z'][1] - ft['depth_m'], 0.04)), (0, (pts['heel_minus_z'][1] + ft['depth_m']) / 2, 0), _SHOE)}")
        for name in CONTACT_POINTS:
            p = pts[name]
            w(f'    <collision name="{leg}_{name}">{_pose(p)}<geometry>{_sphere(r_sphere)}</geometry>'
              f"{_proximity_xml(props)}</collision>")
            w(f"    {_visual(f'{leg}_{name}_marker', _sphere(0.008), p, _MARK)}")
        w("  </link>")
        w(f"  {_revolute(f'{leg}_ankle', f'{leg}_shank', f'{leg}_foot', (0, 0, -1))}")

    # Only sphere-vs-ground contact exists in the original model (§2.7).
    w('  <drake:collision_filter_group name="feet">')
    for leg in LEGS:
        w(f"    <drake:member>{leg}_foot</drake:member>")
    w("    <drake:ignored_collision_filter_group>feet</drake:ignored_collision_filter_group>")
    w("  </drake:collision_filter_group>")
    w("</model>")
    w("</sdf>")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m walker.body.sdf_gen [-o sdf/walker.sdf]``."""
    ap = argparse.ArgumentParser(description="Write the walker SDF (MODEL_SPEC §2).")
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_SDF_PATH)
    args = ap.parse_args(argv)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(walker_sdf())
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
