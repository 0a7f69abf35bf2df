"""Minimum-jerk kernels (MODEL_SPEC §6.4, paper eqs. 3–9). Pure functions, no Drake.

A fifth-order polynomial ``x(t) = sum_k a_k t^k`` from the state
``(x0, v0, ac0)`` to ``(xT, vT, acT)`` in time ``T`` has ``a0 = x0, a1 = v0,
a2 = ac0/2`` and

.. math::

    \\Delta_0 = x_T - x_0 - v_0 T - \\tfrac12 a_{c0} T^2,\\quad
    \\Delta_1 = v_T - v_0 - a_{c0} T,\\quad \\Delta_2 = a_{cT} - a_{c0}

    a_3 = 10\\Delta_0/T^3 - 4\\Delta_1/T^2 + \\Delta_2/(2T)

    a_4 = -15\\Delta_0/T^4 + 7\\Delta_1/T^3 - \\Delta_2/T^2

    a_5 = 6\\Delta_0/T^5 - 3\\Delta_1/T^4 + \\Delta_2/(2T^3)

The model's planner re-plans from the measured state at every instant and commands
the jerk at the plan's own time zero, ``j = 6 a_3``; below ``T = 0.03 s`` it freezes
the last coefficients and evaluates ``j(t') = 6a_3 + 24a_4 t' + 60a_5 t'^2`` at
``t' = 0.03 - T``. The desired acceleration is the integral of that jerk, reset at
every phase start.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def coefficients(x0, v0, a0, xT, vT, aT, T):
    """(a3, a4, a5) of the quintic from (x0, v0, a0) to (xT, vT, aT) in time T > 0.

    Arrays broadcast element-wise (one entry per joint); units rad, rad/s, rad/s², s.
    """
    d0 = xT - x0 - v0 * T - 0.5 * a0 * T * T
    d1 = vT - v0 - a0 * T
    d2 = aT - a0
    T2 = T * T
    T3 = T2 * T
    a3 = 10.0 * d0 / T3 - 4.0 * d1 / T2 + d2 / (2.0 * T)
    a4 = -15.0 * d0 / (T3 * T) + 7.0 * d1 / T3 - d2 / T2
    a5 = 6.0 * d0 / (T3 * T2) - 3.0 * d1 / (T3 * T) + d2 / (2.0 * T3)
    return a3, a4, a5


def evaluate(x0, v0, a0, a3, a4, a5, t):
    """Position, velocity, acceleration and jerk of the quintic at times ``t``.

    ``t`` may be an array of shape (n,), coefficients of shape (m,): results (n, m).
    """
    t = np.asarray(t, float)[..., None]
    x = x0 + v0 * t + 0.5 * a0 * t**2 + a3 * t**3 + a4 * t**4 + a5 * t**5
    v = v0 + a0 * t + 3 * a3 * t**2 + 4 * a4 * t**3 + 5 * a5 * t**4
    a = a0 + 6 * a3 * t + 12 * a4 * t**2 + 20 * a5 * t**3
    j = 6 * a3 + 24 * a4 * t + 60 * a5 * t**2
    return x, v, a, j


def trajectory(x0, xT, T, t, v0=0.0, a0=0.0, vT=0.0, aT=0.0):
    """The nominal (open-loop) minimum-jerk trajectory sampled at ``t`` in [0, T].

    Returns (x, v, a) of shape (len(t), n_joints); beyond T the target state is held.
    This is the "planned" path of the reaching studies' figures and errors.
    """
    x0 = np.atleast_1d(np.asarray(x0, float))
    xT = np.atleast_1d(np.asarray(xT, float))
    v0, a0, vT, aT = (np.broadcast_to(np.asarray(z, float), x0.shape) for z in (v0, a0, vT, aT))
    a3, a4, a5 = coefficients(x0, v0.copy(), a0.copy(), xT, vT.copy(), aT.copy(), float(T))
    tc = np.clip(np.asarray(t, float), 0.0, T)
    x, v, a, _ = evaluate(x0, v0, a0, a3, a4, a5, tc)
    return x, v, a


#: indices into the planner's discrete state vector
N_J = 8
I_ACC = slice(0, N_J)
I_A3 = slice(N_J, 2 * N_J)
I_A4 = slice(2 * N_J, 3 * N_J)
I_A5 = slice(3 * N_J, 4 * N_J)
I_TE = 4 * N_J          # elapsed phase time [s]
I_PHASE = 4 * N_J + 1   # id of the current phase
STATE_SIZE = 4 * N_J + 2


@njit(cache=True)
def planner_update(state, q, qd, qdd, x_t, v_t, a_t, phase_id, duration, h, freeze_below, horizon=0.0):
    """One period of the online planner (MODEL_SPEC §6.4); returns the next state.

    ``state`` layout: [acc integrators(8), frozen a3(8), a4(8), a5(8), t_e, phase_id].
    A new ``phase_id`` resets the integrators and the phase timer (the reference
    model resets its acceleration integrators at every EarlyLate edge).
    ``horizon`` [s] > 0: once the plan has expired (``t_e ≥ T_tot``, the foot not yet down)
    the planner keeps re-planning with the remaining time held at ``horizon``
    (:func:`receding_update`); 0 = as built (nothing is planned after expiry).
    """
    s = state.copy()
    n = q.shape[0]
    if phase_id != s[I_PHASE]:
        s[I_PHASE] = phase_id
        s[I_TE] = 0.0
        for i in range(n):
            s[i] = 0.0
    t_e = s[I_TE]
    T = duration - t_e
    if horizon > 0.0 and t_e >= duration - 1e-9:
        return receding_update(s, q, qd, qdd, x_t, v_t, a_t, h, horizon)
    if T >= freeze_below:
        a3, a4, a5 = coefficients(q, qd, qdd, x_t, v_t, a_t, T)
        for i in range(n):
            s[N_J + i] = a3[i]
            s[2 * N_J + i] = a4[i]
            s[3 * N_J + i] = a5[i]
            s[i] += h * 6.0 * a3[i]
    else:
        tp = freeze_below - T
        for i in range(n):
            j = 6.0 * s[N_J + i] + 24.0 * s[2 * N_J + i] * tp + 60.0 * s[3 * N_J + i] * tp * tp
            s[i] += h * j
    s[I_TE] = t_e + h
    return s


@njit(cache=True)
def receding_update(s, q, qd, qdd, x_t, v_t, a_t, h, horizon):
    r"""The planner past the end of its plan (``planner_update(..., horizon > 0)``; an extension, not
    in the original, whose command is 0 there): re-plan from the measured state to the current
    target with the remaining time held at ``horizon`` = :math:`T_h` and integrate the plan's initial
    jerk, ``∫j += h · 6 a_3(T_h)``, onto the integrator as it stands (no reset). ``s`` is modified
    and returned; ``t_e`` keeps counting.

    For a joint that follows its command (:math:`\ddot q = \int j`) and a fixed target at rest this
    is the linear law

    .. math::

        \dddot q = 6 a_3 = \frac{60\,(x_T - q)}{T_h^3} - \frac{36\,\dot q}{T_h^2} - \frac{9\,\ddot q}{T_h},

    whose poles :math:`s T_h` are the roots of :math:`\sigma^3 + 9\sigma^2 + 36\sigma + 60`
    (−3.64 and −2.68 ± 3.05i: stable, settling time ≈ 1.5 T_h), so the leg keeps moving to the
    balance target instead of coasting at zero commanded acceleration.
    """
    a3, a4, a5 = coefficients(q, qd, qdd, x_t, v_t, a_t, horizon)
    n = q.shape[0]
    for i in range(n):
        s[N_J + i] = a3[i]
        s[2 * N_J + i] = a4[i]
        s[3 * N_J + i] = a5[i]
        s[i] += h * 6.0 * a3[i]
    s[I_TE] = s[I_TE] + h
    return s


@njit(cache=True)
def commanded_acceleration(state, mask, duration, limit, horizon=0.0):
    """``clip(∫j, ±limit) · mask · [t_e < T_tot]`` — the planner's output law (§6.4); with
    ``horizon > 0`` (:func:`receding_update`) the factor ``[t_e < T_tot]`` is dropped."""
    n = mask.shape[0]
    out = np.zeros(n)
    if horizon > 0.0 or state[I_TE] < duration - 1e-9:
        for i in range(n):
            out[i] = min(max(state[i], -limit), limit) * mask[i]
    return out


@njit(cache=True)
def planner_step(state, joint_state, qdd, target, phase_id, duration, h, freeze_below, mask, limit, horizon=0.0):
    """:func:`planner_update` and :func:`commanded_acceleration` in one call, on the blocks'
    packed vectors (``joint_state`` = [q, q̇], ``target`` = [angles, velocities,
    accelerations]). Returns ``(next state, desired acceleration)``. ``horizon``: see
    :func:`planner_update` (0 = as built)."""
    n = N_J
    s = planner_update(state, joint_state[:n], joint_state[n:], qdd, target[:n], target[n:2 * n], target[2 * n:],
                       phase_id, duration, h, freeze_below, horizon)
    return s, commanded_acceleration(s, mask, duration, limit, horizon)
