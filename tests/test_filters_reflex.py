"""Discrete filters (exact ZOH discretisations) and the swing stretch reflex (MODEL_SPEC §5)."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from walker.sensors.filters import filtered_derivative, low_pass_filter, lowpass_coefficient, transport_delay
from walker.model.params import N_MUSCLES, muscle_constants
from walker.spinal.stretch_reflex import S_SW_MAX, S_SW_MIN, StretchReflex
from walker.supraspinal.internal_model import inverse_muscle


def _simulate(system, u, t_end, h):
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(np.atleast_1d(u)))
    s = b.AddSystem(system)
    b.Connect(src.get_output_port(), s.get_input_port())
    log = LogVectorOutput(s.get_output_port(), b, h)
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(t_end)
    lg = log.FindLog(sim.get_context())
    return lg.sample_times(), lg.data()[0]


def test_lowpass_step_response_is_exact_at_the_samples():
    tau, h = 0.01, 1e-3
    t, y = _simulate(low_pass_filter(tau, 1, h), 1.0, 0.05, h)
    np.testing.assert_allclose(y, 1 - np.exp(-t / tau), atol=1e-12)


def test_filtered_derivative_of_a_step_is_the_decaying_exponential_with_the_startup_spike():
    tau, h = 0.015, 1e-3
    t, y = _simulate(filtered_derivative(tau, 1, h), 2.0, 0.05, h)
    # s/(τs+1) of a step of height 2: (2/τ) e^{−t/τ}; zero state → y(0) = u(0)/τ
    np.testing.assert_allclose(y, 2.0 / tau * np.exp(-t / tau), rtol=1e-12)


def test_transport_delay_shifts_by_whole_periods_and_rejects_fractions():
    h = 5e-4
    d = transport_delay(0.0025, 1, h)
    t, y = _simulate(d, 3.0, 0.01, h)
    assert np.all(y[t < 0.0025 - 1e-12] == 0) and np.all(y[t > 0.0025 + 1e-12] == 3.0)
    with pytest.raises(ValueError, match="whole multiple"):
        transport_delay(0.0025, 1, 1e-3)
    assert lowpass_coefficient(0.0, 1e-3) == 0.0


def _reflex_ctx(u, lce, vce, state):
    r = StretchReflex()
    c = r.CreateDefaultContext()
    r.GetInputPort("descending_command").FixValue(c, u)
    r.GetInputPort("fiber_length").FixValue(c, lce)
    r.GetInputPort("fiber_velocity").FixValue(c, vce)
    r.set_initial_state(c, *state)
    return r, c


def test_stretch_reflex_inverts_the_descending_command_when_filters_are_settled():
    """§6.7: with transparent filters and v_ce + u̇ = 0 the reflex returns exactly S̃."""
    mc = muscle_constants()
    rng = np.random.default_rng(0)
    S_des = rng.uniform(0.01, 0.9, N_MUSCLES)
    f_l, f_v = rng.uniform(0.3, 1.0, N_MUSCLES), rng.uniform(0.3, 1.2, N_MUSCLES)
    lce = mc.l_opt * rng.uniform(0.7, 1.2, N_MUSCLES)
    F = S_des * mc.F_max * f_l * f_v
    S, u = inverse_muscle(F, f_l, f_v, lce)
    np.testing.assert_allclose(S, S_des, rtol=1e-12)
    # settled filters: û = u, l̂ = l_ce, DER state = u (u̇̂ = 0), v̂ = 0
    r, c = _reflex_ctx(u, lce, np.zeros(N_MUSCLES), (u, lce, np.zeros(N_MUSCLES), u))
    np.testing.assert_allclose(r.GetOutputPort("stimulation").Eval(c), S_des, rtol=1e-10)


def test_stretch_reflex_law_clip_and_feedthrough():
    mc = muscle_constants()
    n = N_MUSCLES
    u = np.linspace(-0.2, 0.4, n)
    lce, vce = np.full(n, 0.08), np.full(n, -0.3)
    x = (np.full(n, 0.05), np.full(n, 0.01), np.full(n, 0.07), np.full(n, -0.2))
    r, c = _reflex_ctx(u, lce, vce, (x[0], x[2], x[3], x[1]))
    expect = mc.K_l * (x[0] + x[2]) + mc.K_v * ((u - x[1]) / 0.0025 + x[3]) - mc.h
    np.testing.assert_allclose(r.GetOutputPort("stimulation").Eval(c), np.clip(expect, S_SW_MIN, S_SW_MAX), rtol=1e-12)
    out = r.GetOutputPort("stimulation").get_index()
    assert r.HasDirectFeedthrough(r.GetInputPort("descending_command").get_index(), out)
    assert not r.HasDirectFeedthrough(r.GetInputPort("fiber_length").get_index(), out)
    assert not r.HasDirectFeedthrough(r.GetInputPort("fiber_velocity").get_index(), out)
    # one update: every filter state moves by the exact ZOH coefficient
    a = np.exp(-1e-3 / 0.0025)
    nxt = r.EvalUniquePeriodicDiscreteUpdate(c).value()
    np.testing.assert_allclose(nxt[:n], a * x[0] + (1 - a) * u)
    np.testing.assert_allclose(nxt[2 * n : 3 * n], a * x[2] + (1 - a) * lce)
