"""Muscle states that hold a posture at rest (a start-up option beyond the authors' model, issue 11).

As built (MODEL_SPEC §2.9) every muscle starts with A = 0.01 and its tendon exactly slack, so no
muscle pulls at t = 0 and the leg sags under gravity until the activations have risen (tens of
ms: the first movement of every fixed-trunk study carries most of its ankle error).
:func:`equilibrium_muscle_state` starts each muscle instead in isometric equilibrium with the
force the internal model asks of it for holding the initial posture:

.. math::

    \\tilde F = \\mathrm{dist}(\\tilde\\tau(q_0, \\dot q = 0, \\ddot q = 0)),\\quad
    l_{se} = l_{slack}\\,(1 + \\varepsilon_{ref}\\sqrt{\\tilde F/F_{max}}),\\quad
    l_{ce} = l_{mtu} - l_{se},\\quad A:\\; v_{ce}(A, l_{ce}, l_{mtu}) = 0

(A by bisection on [0.01, 1]; muscles asked for no force keep the as-built slack start).
"""
from __future__ import annotations

import numpy as np

from ..model.params import muscle_constants
from .mtu import muscle_outputs


def equilibrium_muscle_state(F_des, l_mtu, A_min: float = 0.01, iterations: int = 60):
    """``(A, l_ce)`` (22 each) holding forces ``F_des`` [N] at MTU lengths ``l_mtu`` [m] with v_ce = 0."""
    mc = muscle_constants()
    F_des = np.clip(np.asarray(F_des, float), 0.0, mc.F_max)
    l_mtu = np.asarray(l_mtu, float)
    active = F_des > 1e-6
    l_se = mc.l_slack * (1.0 + mc.eps_ref * np.sqrt(F_des / mc.F_max))
    l_ce = np.where(active, l_mtu - l_se, l_mtu - mc.l_slack)
    lo, hi = np.full(len(F_des), A_min), np.ones(len(F_des))
    for _ in range(iterations):  # v_ce falls (shortening) as A rises
        mid = 0.5 * (lo + hi)
        v = muscle_outputs(mid, l_ce, l_mtu)[3]
        lo, hi = np.where(v > 0, mid, lo), np.where(v > 0, hi, mid)
    A = np.where(active, 0.5 * (lo + hi), A_min)
    return A, l_ce
