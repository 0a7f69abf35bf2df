"""Foot contact sensing (MODEL_SPEC §2.7): compiled kernels and the :class:`ContactSensor` block.

``contact[leg] = 1`` iff any of the foot's 4 contact-sphere centres is lower than the sphere
radius above the flat ground (the Simscape flag). Heights from the compiled chain of
:mod:`walker.body.kinematics` (floating trunk) or Drake's kinematics (reference, fixed trunk).
"""
from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..body.kinematics import FOOT_ROWS, chain_kinematics
from ..body.plant import FOOT_CONTACT_POINTS, Body
from ..model.params import LEGS, raw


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


class ContactSensor(LeafSystem):
    """Foot contact flags (MODEL_SPEC §2.7) from the contact-sphere heights.

    ``contact[leg] = 1`` iff any of the foot's 4 sphere centres is below the sphere radius
    (model y < r = 1e−5 m), i.e. the sphere's separation distance from the ground plane
    y = 0 (§2.1) is negative -- the Simscape flag, with no force threshold and no
    debouncing. This geometric test was chosen over the plant's ``contact_results`` port:
    it depends on positions only (contact results of a discrete plant depend on the
    applied forces, i.e. on the whole controller), is independent of the contact solver,
    and is exact for the model's flat ground. (For non-flat terrain, query the scene graph
    instead.)

    Input ``state`` (nq + nv): plant state. Output ``contact`` (2): [left, right] ∈ {0, 1}.
    Direct feedthrough from ``state``.
    """

    def __init__(self, body: Body):
        super().__init__()
        self._plant = body.plant
        self._nq = body.plant.num_positions()
        self._feet = tuple(body.foot_frames[leg] for leg in LEGS)
        self._chain = None if body.fixed_trunk else body.chain_constants()
        self._points = FOOT_CONTACT_POINTS.T.copy()  # 3×4, foot frame
        self.radius = float(raw()["body"]["foot"]["contact_sphere"]["radius_m"])
        self._ground = float(raw()["contact"]["ground_top_y_m"])
        self.state_port = self.DeclareVectorInputPort("state", body.num_plant_states)
        # a fixed-trunk body has no compiled chain: Drake's kinematics on a plant context kept in a
        # cache entry of each Context (scratch, no prerequisites), never shared between simulators
        self._plant_context = None if self._chain is not None else self.DeclareCacheEntry(
            "scratch: plant context for the foot poses",
            ValueProducer(allocate=lambda: AbstractValue.Make(self._plant.CreateDefaultContext()),
                          calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self.contact_port = self.DeclareVectorOutputPort("contact", 2, self._CalcContact)

    def sphere_heights(self, x, plant_context=None) -> np.ndarray:
        """2×4 sphere-centre heights above the ground [m] (model y) for plant state ``x``
        (compiled kinematics, :func:`foot_sphere_heights`; Drake's for a fixed trunk)."""
        if self._chain is None:
            return self.sphere_heights_drake(x, plant_context)
        return foot_sphere_heights(np.asarray(x, float), *self._chain, self._points, self._ground)

    def sphere_heights_drake(self, x, plant_context=None) -> np.ndarray:
        """:meth:`sphere_heights` with Drake's kinematics (reference) on ``plant_context``, a
        context of the body's plant used as scratch (default: a fresh one)."""
        ctx = self._plant.CreateDefaultContext() if plant_context is None else plant_context
        self._plant.SetPositions(ctx, np.asarray(x)[: self._nq])
        XL, XR = (f.CalcPoseInWorld(ctx) for f in self._feet)
        # Drake world z = model y (body.R_WM)
        return sphere_heights_kernel(XL.rotation().matrix(), XL.translation(), XR.rotation().matrix(), XR.translation(),
                                     self._points, self._ground)

    def flags(self, x, plant_context=None) -> np.ndarray:
        """[left, right] contact flags for plant state ``x``."""
        return contact_flags_of(self.sphere_heights(x, plant_context), self.radius)

    def _CalcContact(self, context, output):
        scratch = (None if self._plant_context is None
                   else self._plant_context.get_mutable_cache_entry_value(context).GetMutableValueOrThrow())
        output.SetFromVector(self.flags(self.state_port.Eval(context), scratch))
