"""External perturbations of the walking model: the push pulses of the paper's robustness study.

Paper (Ramadan et al. 2022, "Robustness"; MODEL_SPEC §7.1 "Pushes"): force pulses "applied at
the center of the trunk segment", starting at foot contact, lasting 0.2 s, directed forward,
backward, medially or laterally.

:class:`PushPulse` is a source block for the plant's ``applied_spatial_force`` input: a force
``F_W`` [N] (Drake world axes) at the trunk's centre of mass (the trunk body's frame origin,
:func:`walker.body.sdf_gen.trunk_spatial_inertia`), switched on for the plant steps whose start time
lies in ``[t_on, t_on + duration)``:

.. math::  F(t) = F_W \\quad \\text{if } t_{on} \\le t < t_{on} + \\Delta t, \\text{ else } 0

With a discrete plant of period ``h`` the pulse acts on exactly ``round(Δt / h)`` steps (the
comparisons carry a 10⁻⁶·h margin against rounding of the step times), so its impulse is
``F_W Δt`` whatever the onset. The pulse lives entirely in the context (a numeric parameter
``[t_on, Δt, Fx, Fy, Fz]``), so one walked-up context can be copied and re-used for many pulses
(``context.SetTimeStateAndParametersFrom``) — the push study does exactly that.

Direction convention (:func:`push_direction`): *forward* and *backward* are along the walking
heading; *lateral* points away from the midline on the side of the **stance leg at onset** (the
leg whose heel strike starts the pulse: at a left heel strike, lateral is to the walker's left),
*medial* points toward the other (swing) side.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex

from ..model.names import DIRECTION_ANGLE_DEG, PUSH_DIRECTIONS  # noqa: F401  (DIRECTION_ANGLE_DEG re-exported)

#: the paper's four push directions
DIRECTIONS = PUSH_DIRECTIONS

#: parameter layout of :class:`PushPulse`
_T_ON, _DUR, _F = 0, 1, slice(2, 5)


def push_direction(direction: str, heading_xy, stance_leg: str) -> np.ndarray:
    """Unit push direction in Drake world axes (x forward, y left, z up).

    ``heading_xy``: walking direction in the ground plane (Drake x, y; need not be unit).
    ``stance_leg``: ``"left"`` or ``"right"``, the leg whose heel strike starts the pulse.
    Lateral = toward the stance leg's side, medial = toward the other side (module docstring).
    """
    h = np.asarray(heading_xy, float)[:2]
    n = float(np.hypot(h[0], h[1]))
    if not n > 0:
        raise ValueError(f"heading {heading_xy!r} has no horizontal direction")
    fwd = np.array([h[0] / n, h[1] / n, 0.0])
    left = np.array([-fwd[1], fwd[0], 0.0])
    if stance_leg not in ("left", "right"):
        raise ValueError(f"stance_leg must be 'left' or 'right', got {stance_leg!r}")
    out_side = left if stance_leg == "left" else -left
    table = {"forward": fwd, "backward": -fwd, "lateral": out_side, "medial": -out_side}
    if direction not in table:
        raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    return table[direction]



def push_direction_angle(angle_deg: float, heading_xy, stance_leg: str) -> np.ndarray:
    """Unit horizontal push direction at ``angle_deg`` from the heading, turning toward the stance
    leg's side (Drake world axes):

    .. math::  u = \\cos\\alpha\\, \\hat h + \\sin\\alpha\\, \\hat s

    with ĥ the forward and ŝ the lateral (stance-side) unit vector of :func:`push_direction`, so
    0° = forward, 90° = lateral, 180° = backward, 270° = medial (:data:`DIRECTION_ANGLE_DEG`).
    """
    a = np.deg2rad(float(angle_deg))
    return np.cos(a) * push_direction("forward", heading_xy, stance_leg) + np.sin(a) * push_direction(
        "lateral", heading_xy, stance_leg)


class PushPulse(LeafSystem):
    """A rectangular force pulse at a body's origin (see the module docstring).

    Output ``spatial_force``: ``[ExternallyAppliedSpatialForce]`` for the plant's
    ``applied_spatial_force`` input. Numeric parameter ``[t_on s, duration s, Fx, Fy, Fz N]``
    (Drake world axes), default: no pulse. Set it with :meth:`set_pulse`.
    """

    def __init__(self, body_index, period: float):
        super().__init__()
        self._body_index = body_index
        self._eps = 1e-6 * float(period)
        self._param = self.DeclareNumericParameter(BasicVector(np.array([np.inf, 0.0, 0.0, 0.0, 0.0])))
        self.DeclareAbstractOutputPort(
            "spatial_force", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._CalcForce,
            prerequisites_of_calc={self.time_ticket(), self.numeric_parameter_ticket(NumericParameterIndex(self._param))},
        )

    def set_pulse(self, context, t_on: float, duration: float, force_W) -> None:
        """Pulse ``force_W`` [N] (Drake world) from ``t_on`` [s] for ``duration`` [s] (``context``: this block's)."""
        f = np.asarray(force_W, float)
        if f.shape != (3,) or not np.all(np.isfinite(f)) or not duration >= 0:
            raise ValueError(f"set_pulse: need a finite 3-vector force and duration >= 0, got {force_W!r}, {duration!r}")
        context.get_mutable_numeric_parameter(self._param).SetFromVector(np.concatenate([[t_on, duration], f]))

    def pulse(self, context) -> tuple[float, float, np.ndarray]:
        """``(t_on, duration, F_W)`` of ``context``."""
        p = context.get_numeric_parameter(self._param).get_value()
        return float(p[_T_ON]), float(p[_DUR]), np.array(p[_F])

    def force_at(self, context, t: float) -> np.ndarray:
        """The applied force [N] at time ``t`` (the pulse law of the module docstring)."""
        t_on, dur, f = self.pulse(context)
        on = t_on - self._eps <= t < t_on + dur - self._eps
        return f if on else np.zeros(3)

    def _CalcForce(self, context, output):
        F = ExternallyAppliedSpatialForce()
        F.body_index = self._body_index
        F.p_BoBq_B = np.zeros(3)
        F.F_Bq_W = SpatialForce(np.zeros(3), self.force_at(context, context.get_time()))
        output.set_value([F])
