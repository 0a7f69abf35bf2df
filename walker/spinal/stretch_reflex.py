"""Spinal layer (MODEL_SPEC §4–5).

* :class:`StretchReflex` — the generic stretch reflex of the swing leg (§5, paper eq. 16),
  evaluated for all 22 muscles at all times.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem

from ..model.params import N_MUSCLES, muscle_constants, raw
from ..sensors.filters import HOLDS, foh_coefficient, lowpass_coefficient

_CLIP = raw()["muscles"]["shared"]["swing_stim_clip"]
#: stretch-reflex output limits (§5)
S_SW_MIN, S_SW_MAX = float(_CLIP[0]), float(_CLIP[1])
#: time constant of the four reflex filters [s] (§5; the paper's Δt_u = Δt_u̇ = Δt_l = Δt_v)
REFLEX_FILTER_TAU = float(raw()["control"]["delays_s"]["short"])


class StretchReflex(LeafSystem):
    """Generic stretch reflex with descending modulation (MODEL_SPEC §5).

    .. math::

        S_{sw} = \\mathrm{clip}\\big(K_l(\\hat u + \\hat l_{ce}) + K_v(\\hat{\\dot u} + \\hat v_{ce}) - h,\\;0.001,\\;1\\big)

    with ``û = LPF(u)``, ``u̇̂ = DER(u)``, ``l̂ = LPF(l_ce)``, ``v̂ = LPF(v_ce)``, all
    first-order with τ = 2.5 ms (exact discretisation, :mod:`walker.sensors.filters`);
    K_l = 5 1/m, K_v = 0.03 s/m, h = 0.65; l_ce in metres (not normalised, §8 item 19).

    Inputs ``descending_command`` (u, 22, m), ``fiber_length`` (l_ce, 22, m),
    ``fiber_velocity`` (v_ce, 22, m/s). Output ``stimulation`` (22): direct
    feedthrough from ``descending_command`` only (through the derivative filter).
    Discrete state (88): [LPF u, DER-u state, LPF l_ce, LPF v_ce].

    ``hold="foh"`` (not the walking model's): the four filters in their first-order-hold form
    (:func:`walker.sensors.filters.foh_coefficient`, state ``z``, filter output ``z + c·input``),
    so the output has direct feedthrough from all three inputs. With the inverse muscle model's
    command ``u = (S̃ + h)/K_l − l_ce`` the continuous reflex reduces to a lead filter of S̃,
    ``LPF(S̃) + (K_v/K_l) DER(S̃)``, because ``DER(l_ce) = LPF(v_ce)`` when ``v_ce = l̇_ce``; the
    zero-order hold breaks that identity (for a fibre shortening at constant v_ce its DER(l_ce)
    is 1/(1 − a)·h/τ = 1.21 v_ce at h = 1 ms), leaving a spurious K_v(LPF v_ce − DER l_ce) ≈ −0.21 K_v v_ce
    and a lead 1.21× the continuous one, and the LPFs lag h/2 more. The first-order hold is exact
    for inputs linear between samples, as the authors' continuous (ode15s) fixed-trunk model is.
    """

    def __init__(self, period: float = 1e-3, tau: float = REFLEX_FILTER_TAU, hold: str = "zoh"):
        super().__init__()
        if hold not in HOLDS:
            raise ValueError(f"stretch-reflex hold must be one of {', '.join(HOLDS)}, got {hold!r}")
        self.period, self.tau, self.hold = float(period), float(tau), hold
        self._a = lowpass_coefficient(tau, period)
        #: first-order-hold feedthrough (0 = the zero-order hold)
        self._c = foh_coefficient(tau, period) if hold == "foh" else 0.0
        mc = muscle_constants()
        self._Kl, self._Kv, self._h = mc.K_l, mc.K_v, mc.h
        n = N_MUSCLES
        self.descending_command_port = self.DeclareVectorInputPort("descending_command", n)
        self.fiber_length_port = self.DeclareVectorInputPort("fiber_length", n)
        self.fiber_velocity_port = self.DeclareVectorInputPort("fiber_velocity", n)
        self._state_index = self.DeclareDiscreteState(4 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._DoUpdate)
        inputs = {self.descending_command_port.ticket()}
        if hold == "foh":
            inputs |= {self.fiber_length_port.ticket(), self.fiber_velocity_port.ticket()}
        self.stimulation_port = self.DeclareVectorOutputPort(
            "stimulation", n, self._CalcStimulation, prerequisites_of_calc={self.xd_ticket()} | inputs,
        )

    def set_initial_state(self, context, u0, l_ce0, v_ce0, udot_state0=0.0):
        """Filters at t = 0: LPFs at the given values, DER filter's LPF at ``udot_state0`` (default 0,
        as built: the first u̇ output is the spike u(0)/τ; ``udot_state0 = u0`` starts it settled,
        u̇ = 0). With ``hold="foh"`` these are the filter outputs at t = 0, whose inputs are
        (u0, u0, l_ce0, v_ce0); the state is the output minus ``c`` times the input."""
        n = N_MUSCLES
        x = np.empty(4 * n)
        x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :] = u0, udot_state0, l_ce0, v_ce0
        if self._c:
            x -= self._c * np.concatenate([np.broadcast_to(u0, (n,)), np.broadcast_to(u0, (n,)),
                                           np.broadcast_to(l_ce0, (n,)), np.broadcast_to(v_ce0, (n,))])
        context.SetDiscreteState(self._state_index, x)

    def filter_outputs(self, x, u, l_ce, v_ce) -> np.ndarray:
        """The four filters' outputs (88) for state ``x`` and the current inputs (``x`` itself for the zero-order hold)."""
        x = np.asarray(x, float)
        if not self._c:
            return x
        return x + self._c * np.concatenate([u, u, l_ce, v_ce])

    def stimulation(self, x, u, l_ce=None, v_ce=None) -> np.ndarray:
        """Output law for filter state ``x`` (88) and current command ``u`` (22) (and, ``hold="foh"``,
        the current ``l_ce``, ``v_ce``)."""
        u = np.asarray(u, float)
        y = self.filter_outputs(x, u, l_ce, v_ce) if self._c else np.asarray(x, float)
        return _reflex_output(y, u, self.tau, self._Kl, self._Kv, self._h, S_SW_MIN, S_SW_MAX)

    def filter_step(self, x, u, l_ce, v_ce) -> np.ndarray:
        """The filters' state after one period with these inputs."""
        if not self._c:
            return _reflex_filter_step(x, u, l_ce, v_ce, self._a)
        a, c = self._a, self._c
        return a * np.asarray(x, float) + (1.0 - a) * (1.0 - c) * np.concatenate([u, u, l_ce, v_ce])

    def _CalcStimulation(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        u = self.descending_command_port.Eval(context)
        if self._c:
            output.SetFromVector(self.stimulation(x, u, self.fiber_length_port.Eval(context), self.fiber_velocity_port.Eval(context)))
        else:
            output.SetFromVector(self.stimulation(x, u))

    def _DoUpdate(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).get_value()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            self.filter_step(x, self.descending_command_port.Eval(context), self.fiber_length_port.Eval(context),
                             self.fiber_velocity_port.Eval(context))
        )


@njit(cache=True)
def _reflex_output(x, u, tau, K_l, K_v, h, s_min, s_max):
    n = u.shape[0]
    out = np.empty(n)
    for i in range(n):
        udot = (u[i] - x[n + i]) / tau
        s = K_l * (x[i] + x[2 * n + i]) + K_v * (udot + x[3 * n + i]) - h
        # clip, but let a NaN through (np.clip semantics) so that a diverging run is detected
        out[i] = s if s != s else min(max(s, s_min), s_max)
    return out


@njit(cache=True)
def _reflex_filter_step(x, u, l_ce, v_ce, a):
    n = u.shape[0]
    out = np.empty(4 * n)
    b = 1.0 - a
    for i in range(n):
        out[i] = a * x[i] + b * u[i]
        out[n + i] = a * x[n + i] + b * u[i]
        out[2 * n + i] = a * x[2 * n + i] + b * l_ce[i]
        out[3 * n + i] = a * x[3 * n + i] + b * v_ce[i]
    return out
