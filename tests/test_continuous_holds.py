"""Discretisations that follow the authors' continuous (ode15s) fixed-trunk model (issue 11):
first-order-hold filters, the stimulation held at its mid-period value, the mid-period muscle force.

Each is checked against the closed-form solution of the continuous equation it discretises."""
import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from walker.model.params import N_MUSCLES, muscle_constants
from walker.muscles.mtu import TAU_ACT, StimulationMidpoint, activation_midpoint_weight, force_midpoint, muscle_outputs, muscle_step
from walker.sensors.filters import foh_coefficient, low_pass_filter, lowpass_state_for_output
from walker.spinal.stretch_reflex import StretchReflex
from walker.studies import reaching as R
from walker.studies.fixed_settings import effective_setting

H = 1e-3


def _run_filter(sys, u, x0):
    ctx = sys.CreateDefaultContext()
    ctx.SetDiscreteState(x0)
    y = []
    for uk in u:
        sys.get_input_port().FixValue(ctx, [uk])
        y.append(sys.get_output_port().Eval(ctx)[0])
        ctx.SetDiscreteState(sys.EvalUniquePeriodicDiscreteUpdate(ctx).value())
    return np.array(y)


def test_first_order_hold_lowpass_is_exact_for_a_ramp_the_zero_order_hold_lags_it():
    tau, v = 0.0025, 2.0
    t = np.arange(0.0, 0.03, H)
    u = v * t
    exact = v * (t - tau * (1.0 - np.exp(-t / tau)))  # 1/(τs+1) of a ramp from rest
    foh = _run_filter(low_pass_filter(tau, 1, H, hold="foh"), u, lowpass_state_for_output([0.0], [0.0], tau, H, "foh"))
    zoh = _run_filter(low_pass_filter(tau, 1, H), u, [0.0])
    np.testing.assert_allclose(foh, exact, atol=1e-13)
    # the zero-order hold's ramp lag is h/(1 − a) = 3.03 ms instead of τ = 2.5 ms
    lag = (u[-1] - zoh[-1]) / v
    assert lag == pytest.approx(H / (1.0 - np.exp(-H / tau)), rel=1e-4) and lag > tau + 0.45 * H
    assert foh_coefficient(0.0, H) == 1.0  # τ = 0: undelayed (y = u)


def test_first_order_hold_reflex_is_the_continuous_lead_filter_of_the_inverse_model():
    """With u = (S̃ + h)/K_l − l_ce (the inverse muscle model) and v_ce = dl_ce/dt the continuous reflex is
    exactly (1 + (K_v/K_l) s)/(τ s + 1) S̃. Measured RMS error: first-order hold 1.4e-5, zero-order hold
    2.3e-3 (the lead itself moves S by 4.7e-3)."""
    n = N_MUSCLES
    t = np.arange(0.0, 0.5, H)
    w_l, w_s = 2 * np.pi * 7.0, 2 * np.pi * 3.0
    l, v = 0.05 + 0.01 * np.sin(w_l * t), 0.01 * w_l * np.cos(w_l * t)
    S_t = 0.2 + 0.1 * np.sin(w_s * t)
    err = {}
    for hold in ("zoh", "foh"):
        r = StretchReflex(period=H, hold=hold)
        u = (S_t + r._h) / r._Kl - l
        Hj = (1 + 1j * w_s * r._Kv / r._Kl) / (1 + 1j * w_s * r.tau)
        cont = 0.2 + 0.1 * np.abs(Hj) * np.sin(w_s * t + np.angle(Hj))  # steady state (transient e^{-t/τ} gone by 0.1 s)
        ctx = r.CreateDefaultContext()
        r.set_initial_state(ctx, np.full(n, u[0]), np.full(n, l[0]), np.full(n, v[0]), np.full(n, u[0]))
        out = []
        for k in range(len(t)):
            for port, val in (("descending_command", u[k]), ("fiber_length", l[k]), ("fiber_velocity", v[k])):
                r.GetInputPort(port).FixValue(ctx, np.full(n, val))
            out.append(r.GetOutputPort("stimulation").Eval(ctx)[0])
            ctx.SetDiscreteState(r.EvalUniquePeriodicDiscreteUpdate(ctx).value())
        m = t > 0.1
        err[hold] = np.sqrt(np.mean((np.array(out)[m] - cont[m]) ** 2))
    assert err["foh"] < 5e-5 and err["zoh"] > 1e-3, err
    fo = StretchReflex(period=H, hold="foh")
    out = fo.GetOutputPort("stimulation").get_index()
    for port in ("descending_command", "fiber_length", "fiber_velocity"):
        assert fo.HasDirectFeedthrough(fo.GetInputPort(port).get_index(), out)
    with pytest.raises(ValueError, match="hold must be one of zoh, foh"):
        StretchReflex(period=H, hold="tustin")


def test_stimulation_held_at_mid_period_integrates_a_moving_stimulation_exactly():
    """dA/dt = (S − A)/τ_A with S ramping: the midpoint hold is exact for a linear S, the start hold lags r·h/2."""
    n = N_MUSCLES
    r_s, A0, S0 = 5.0, 0.05, 0.05  # S rises 5 /s
    t = np.arange(0.0, 0.1, H)
    S = S0 + r_s * t
    exact = S - r_s * TAU_ACT + (A0 - S0 + r_s * TAU_ACT) * np.exp(-t / TAU_ACT)
    mid = StimulationMidpoint(H)
    assert activation_midpoint_weight(H) == pytest.approx(0.5, abs=0.01)
    l_mtu = np.full(n, 0.3)
    l_ce = l_mtu - muscle_constants().l_slack
    A_mid, A_start = [np.full(n, A0)], [np.full(n, A0)]
    for k in range(len(t) - 1):
        prev = S[k] - r_s * H  # the ramp had been running before t = 0
        A_mid.append(muscle_step(A_mid[-1], l_ce, mid.held(np.full(n, S[k]), np.full(n, prev)), l_mtu, np.zeros(n), H, 1)[0])
        A_start.append(muscle_step(A_start[-1], l_ce, np.full(n, S[k]), l_mtu, np.zeros(n), H, 1)[0])
    A_mid, A_start = np.array(A_mid)[:, 0], np.array(A_start)[:, 0]
    np.testing.assert_allclose(A_mid, exact, atol=1e-12)
    assert exact[-1] - A_start[-1] == pytest.approx(r_s * H / 2, rel=0.05)
    # clipped to the stimulation range
    assert np.all(mid.held(np.full(n, 0.001), np.full(n, 0.5)) == 0.001) and np.all(mid.held(np.ones(n), np.zeros(n)) == 1.0)


def test_force_midpoint_is_the_force_half_a_period_ahead():
    """Against the fibre ODE integrated finely over h/2 (A held, l_mtu moving at v_mtu) from an isometric
    state: the mid-period force is 13x closer to it than the period-start force the plant holds as built
    (measured 0.0048 against 0.060 F_max, the fibre's fast response makes up the rest)."""
    mc = muscle_constants()
    n = N_MUSCLES
    rng = np.random.default_rng(1)
    A = rng.uniform(0.2, 0.8, n)
    l_ce = mc.l_opt * rng.uniform(0.9, 1.05, n)
    f_l = muscle_outputs(A, l_ce, l_ce + 1.02 * mc.l_slack)[1]
    l_mtu = l_ce + mc.l_slack * (1.0 + mc.eps_ref * np.sqrt(A * f_l))  # F = A F_max f_l: f_v = 1
    v_mtu = rng.uniform(-0.3, 0.3, n)
    F, _, _, v_ce = muscle_outputs(A, l_ce, l_mtu)
    Fm = force_midpoint(l_ce, l_mtu, v_mtu, v_ce, H)
    N = 2000
    dt, l = H / 2 / N, l_ce.copy()
    for k in range(N):
        l = l + dt * muscle_outputs(A, l, l_mtu + v_mtu * k * dt)[3]
    F_ahead = muscle_outputs(A, l, l_mtu + v_mtu * H / 2)[0]
    err, change = np.max(np.abs(Fm - F_ahead) / mc.F_max), np.max(np.abs(F_ahead - F) / mc.F_max)
    assert change > 0.03 and err < 0.15 * change, (err, change)


def test_authors_setting_holds_as_the_continuous_model_and_as_built_does_not():
    st = effective_setting(R.ReachScenario(study="random", model="authors_fixed"))
    assert (st.reflex_hold, st.state_estimate_hold, st.torque_hold, st.activation_hold) == ("foh", "foh", "midpoint", "midpoint")
    st = effective_setting(R.ReachScenario(study="random"))
    assert (st.reflex_hold, st.state_estimate_hold, st.torque_hold, st.activation_hold) == ("zoh", "zoh", "start", "start")
    st = effective_setting(R.ReachScenario(study="random", model="authors_fixed", reflex_hold="zoh", torque_hold="start"))
    assert (st.reflex_hold, st.torque_hold, st.activation_hold) == ("zoh", "start", "midpoint")
