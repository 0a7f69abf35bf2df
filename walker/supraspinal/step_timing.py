r"""Step timing from the extrapolated centre of mass (an extension, not in the original; issue 10).

As built the state machine's early swing lasts a fixed 0.6·StepDur (MODEL_SPEC §6.1), so the
first step after a push lands when it would have landed without it. Humans shorten the step
after a lateral push. This rule ends early swing sooner when Hof's extrapolated centre of mass
(XcoM) leaves a band around the stance foot in the lateral direction:

.. math::

    \xi = \pm\left(d_{S,z} + \frac{v_{h,z}}{\omega_0}\right),\qquad \omega_0 = \sqrt{g / l_0}

with ``d_S`` the trunk COM minus the stance ankle and ``v_h`` the trunk COM velocity (the filtered
body sensors of MODEL_SPEC §2.10, heading frame, z to the right), "+" for left stance and "−" for
right stance, so that ξ is the XcoM's distance from the stance ankle toward the swing-leg side
(unperturbed walking, drake set: −0.003 … 0.145 m during early swing). Early swing then ends at the
first update with

.. math::

    t \ge T_{early}\quad\text{(as built)}\qquad\text{or}\qquad
    t \ge T_{min}\ \wedge\ (\xi < \xi_{lo}\ \vee\ \xi > \xi_{hi}),

i.e. a push toward the stance side (XcoM over or beyond the stance foot: the other leg must take
the next step soon) or toward the swing side (the swing foot must get under the XcoM soon) cuts
early swing short, never below ``T_min``. ``T_min = 0`` is off (as built).
"""
from __future__ import annotations

import math

from numba import njit

from ..sensors.layout import D_LEFT, D_RIGHT, V_HEADING

#: the pendulum length of ω0 = √(g/l0) [m] (trunk COM height ≈ 1 m; as in results/push/drake-1.51-sap/diagnosis.md)
PENDULUM_LENGTH = 1.0
OMEGA0 = math.sqrt(9.81 / PENDULUM_LENGTH)


@njit(cache=True)
def xcom_inward(sensors13, left_stance):
    """ξ [m]: the lateral XcoM's distance from the stance ankle toward the swing-leg side (module docstring)."""
    if left_stance:
        return sensors13[D_LEFT + 2] + sensors13[V_HEADING + 2] / OMEGA0
    return -(sensors13[D_RIGHT + 2] + sensors13[V_HEADING + 2] / OMEGA0)


@njit(cache=True)
def early_swing_ends(time_in_state, early_duration, tol, sensors13, left_stance, t_min, xi_lo, xi_hi):
    """Whether early swing ends at this update: as built at ``time_in_state ≥ early_duration − tol``;
    with ``t_min > 0`` also once ``time_in_state ≥ t_min − tol`` and ξ is outside ``[xi_lo, xi_hi]``."""
    if time_in_state >= early_duration - tol:
        return True
    if t_min > 0.0 and time_in_state >= t_min - tol:
        xi = xcom_inward(sensors13, left_stance)
        return xi < xi_lo or xi > xi_hi
    return False
