"""Tests of walker.muscles.mtu: kernels against closed forms and the spec's recorded values,
the discrete integrator against a tight-tolerance reference, the Drake blocks against the
kernels (MODEL_SPEC §2.9, §3)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from walker.model import params
from walker.muscles import mtu as m

MC = params.muscle_constants()
SHARED = params.raw()["muscles"]["shared"]
N = params.N_MUSCLES
Q0 = params.initial_joint_angles()
DEG = np.pi / 180.0


def idx(leg, muscle):
    return params.muscle_index(leg, muscle)


def jdx(leg, joint):
    return params.joint_index(leg, joint)


def single(i, A, l_ce, l_mtu):
    """muscle_outputs for muscle i alone (other muscles at a harmless state)."""
    Av = np.full(N, 0.5)
    lce = MC.l_opt.copy()
    lmtu = MC.l_opt + MC.l_slack
    Av[i], lce[i], lmtu[i] = A, l_ce, l_mtu
    F, f_l, f_v, v_ce = m.muscle_outputs(Av, lce, lmtu)
    return F[i], f_l[i], f_v[i], v_ce[i]


# --------------------------------------------------------------------------- §3.3 curves


def test_force_length_closed_form():
    w, c = MC.w, MC.c
    for i in range(N):
        lopt, lslack = MC.l_opt[i], MC.l_slack[i]
        for lt, expected in [(1.0, 1.0), (1.0 + w, c), (1.0 - w, c)]:
            _, f_l, _, _ = single(i, 0.3, lt * lopt, lt * lopt + lslack)
            assert f_l == pytest.approx(expected, rel=1e-12)
        lt = 1.2
        _, f_l, _, _ = single(i, 0.3, lt * lopt, lt * lopt + lslack)
        assert f_l == pytest.approx(np.exp(np.log(c) * abs((lt - 1) / w) ** 3), rel=1e-12)


def test_series_elastic_thresholds():
    eps_ref = MC.eps_ref
    for i in range(N):
        lopt, lslack, Fmax = MC.l_opt[i], MC.l_slack[i], MC.F_max[i]
        F, *_ = single(i, 0.5, lopt, lopt + lslack)  # slack (up to rounding of l_mtu - l_ce)
        assert F == pytest.approx(0.0, abs=1e-20)
        F, *_ = single(i, 0.5, lopt, lopt + lslack * (1 - 1e-3))  # slack tendon
        assert F == 0.0
        F, *_ = single(i, 0.5, lopt, lopt + lslack * (1 + eps_ref))  # reference strain
        assert F == pytest.approx(Fmax, rel=1e-9)
        F, *_ = single(i, 0.5, lopt, lopt + lslack * (1 + 0.5 * eps_ref))
        assert F == pytest.approx(0.25 * Fmax, rel=1e-9)


def test_parallel_and_buffer_elastic_thresholds():
    """f_pe and f_be seen through f_v = (f_se + f_be) / (A f_l + f_pe + eps)."""
    w, eps = MC.w, SHARED["eps_denominator"]
    assert eps == pytest.approx(2.22e-16, rel=1e-2)
    for i in range(N):
        lopt, lslack = MC.l_opt[i], MC.l_slack[i]
        f_se = 0.3
        l_se = lslack * (1 + MC.eps_ref * np.sqrt(f_se))
        # l~ = 1 + w, A = 0: f_pe = 1, f_l = c -> f_v = f_se / (1 + eps)
        _, _, f_v, _ = single(i, 0.0, (1 + w) * lopt, (1 + w) * lopt + l_se)
        assert f_v == pytest.approx(f_se, rel=1e-9)
        # l~ = 1 + w/2: f_pe = 1/4
        _, f_l, f_v, _ = single(i, 0.2, (1 + w / 2) * lopt, (1 + w / 2) * lopt + l_se)
        assert f_v == pytest.approx(f_se / (0.2 * f_l + 0.25), rel=1e-9)
        # l~ = 1 (and just below): no parallel element
        _, f_l, f_v, _ = single(i, 0.2, lopt, lopt + l_se)
        assert f_v == pytest.approx(f_se / 0.2, rel=1e-9)
        # l~ = 1 - w - w/2: f_be = 1, slack tendon -> f_v = 1 / (A f_l + eps)
        lt = 1 - 1.5 * w
        _, f_l, f_v, _ = single(i, 0.2, lt * lopt, lt * lopt + lslack)
        assert f_v == pytest.approx(1.0 / (0.2 * f_l), rel=1e-9)
        # l~ just above 1 - w: no buffer, slack tendon -> f_v = 0, v_ce = -v_max
        lt = 1 - w + 1e-6
        F, _, f_v, v_ce = single(i, 0.2, lt * lopt, lt * lopt + lslack)
        assert F == pytest.approx(0.0, abs=1e-20) and f_v == pytest.approx(0.0, abs=1e-20)
        assert v_ce == pytest.approx(-MC.v_max[i], rel=1e-14)


def forward_fv(vt):
    """Spec §3.3 forward force-velocity law f_v(v~)."""
    K, Nn = MC.K, MC.N
    if vt <= 0:
        return (1 + vt) / (1 - K * vt)
    return Nn + (Nn - 1) * (vt - 1) / (1 + 7.56 * K * vt)


def test_force_velocity_round_trip():
    """f_v(v~) by the forward law, state built to produce it, inverse law gives v~ back."""
    grid = np.linspace(-1.0, 1.0, 81)
    for i in range(N):
        lopt, lslack, vmax = MC.l_opt[i], MC.l_slack[i], MC.v_max[i]
        for vt in grid:
            fv = forward_fv(vt)
            # l_ce = l_opt, A = 1: f_l = 1, f_pe = f_be = 0 -> f_v = f_se / (1 + eps)
            f_se = fv * (1.0 + SHARED["eps_denominator"])
            l_mtu = lopt + lslack * (1 + MC.eps_ref * np.sqrt(f_se))
            _, _, f_v, v_ce = single(i, 1.0, lopt, l_mtu)
            assert f_v == pytest.approx(fv, rel=1e-12, abs=1e-15)
            assert v_ce / vmax == pytest.approx(vt, abs=1e-10)
    # and the pure inverse on a fine grid, both branches plus the regularisation above N
    for vt in np.linspace(-1.0, 1.0, 2001):
        g, _ = m._fv_inverse(forward_fv(vt))
        assert g == pytest.approx(vt, abs=1e-12)
    for fv in (1.6, 3.0, 100.0):
        assert m._fv_inverse(fv)[0] == pytest.approx(1 + 0.01 * (fv - MC.N), rel=1e-14)


def test_inverse_fv_derivative_is_exact():
    """The Newton derivative dg/df_v matches finite differences inside each branch."""
    for fv in (0.0, 0.3, 0.99, 1.01, 1.2, 1.45, 1.49, 2.0, 10.0):
        h = 1e-7
        fd = (m._fv_inverse(fv + h)[0] - m._fv_inverse(fv - h)[0]) / (2 * h)
        assert m._fv_inverse(fv)[1] == pytest.approx(fd, rel=1e-5)


# --------------------------------------------------------------------------- activation


def test_activation_step_response_closed_form():
    dt, tau = 1e-3, MC.tau_act
    A = np.zeros(N)
    l_mtu = m.mtu_lengths(Q0)
    l_ce = l_mtu - m.L_SLACK
    for k in range(1, 61):
        A, l_ce = m.muscle_step(A, l_ce, np.ones(N), l_mtu, np.zeros(N), dt, m.DEFAULT_SUBSTEPS)
        np.testing.assert_allclose(A, 1.0 - np.exp(-k * dt / tau), rtol=0, atol=1e-14)


# --------------------------------------------------------------------------- §3.2 geometry


def test_initial_fiber_lengths_reproduce_mat_files():
    """l_ce(0) = l_mtu(q0) - l_slack reproduces init_l_left/right.mat (MODEL_SPEC §2.9)."""
    l_ce0 = m.mtu_lengths(Q0) - m.L_SLACK
    np.testing.assert_allclose(l_ce0[:11], params.mat_file("init_l_left"), rtol=0, atol=1e-7)
    np.testing.assert_allclose(l_ce0[11:], params.mat_file("init_l_right"), rtol=0, atol=1e-7)


def test_polynomial_coefficients_follow_the_formulas():
    for muscle, atts in params.raw()["muscles"]["attachments"].items():
        for a in atts:
            if a["type"] == "cosine_polynomial":
                c0 = (a["rMx"] - a["rMn"]) / (a["qMn"] - a["qMx"]) ** 2
                c1 = c0 / 3 * (a["qRef"] - a["qMx"]) ** 3 - a["rMx"] * a["qRef"]
                assert a["c0"] == pytest.approx(c0, rel=1e-12), muscle
                assert a["c1"] == pytest.approx(c1, rel=1e-12), muscle


def sample_angles(rng, n):
    lim = params.joint_limits()
    return [rng.uniform(lim.q_min, lim.q_max) for _ in range(n)] + [Q0]


def test_moment_arms_are_minus_length_gradient_over_pennation():
    rng = np.random.default_rng(1)
    rho = np.zeros((params.N_JOINTS, N))
    for leg in params.LEGS:
        for muscle, atts in params.raw()["muscles"]["attachments"].items():
            for a in atts:
                rho[jdx(leg, a["joint"]), idx(leg, muscle)] = a["rho"]
    attached = rho > 0
    for q in sample_angles(rng, 5):
        R = m.moment_arm_matrix(q)
        dl_dq = np.empty((params.N_JOINTS, N))
        for j in range(params.N_JOINTS):
            h = np.zeros(params.N_JOINTS)
            h[j] = 1e-6
            dl_dq[j] = (m.mtu_lengths(q + h) - m.mtu_lengths(q - h)) / 2e-6
        np.testing.assert_allclose(R[attached], -dl_dq[attached] / rho[attached], atol=1e-8)
        assert np.all(R[~attached] == 0.0)
        np.testing.assert_allclose(dl_dq[~attached], 0.0, atol=1e-12)


def test_moment_arm_rows_of_the_spec():
    """The explicit torque equations of §3.2, per leg, at a few postures."""
    att = params.raw()["muscles"]["attachments"]

    def r_poly(muscle, joint, q):
        a = next(a for a in att[muscle] if a["joint"] == joint)
        return a["rMx"] - a["c0"] * (q - a["qMx"]) ** 2

    rng = np.random.default_rng(2)
    for q in sample_angles(rng, 3):
        R = m.moment_arm_matrix(q)
        for leg in params.LEGS:
            qk, qa = q[jdx(leg, "knee")], q[jdx(leg, "ankle")]
            rows = {
                "hip_pitch": {"HFL": -0.08, "GLU": 0.08, "HAM": 0.08, "RF": -0.08},
                "hip_roll": {"HAB": 0.06, "HAD": -0.03},
                "knee": {
                    "HAM": -0.05,
                    "RF": r_poly("RF", "knee", qk),
                    "VAS": r_poly("VAS", "knee", qk),
                    "BFSH": -0.04,
                    "GAS": -r_poly("GAS", "knee", qk),
                },
                "ankle": {
                    "GAS": r_poly("GAS", "ankle", qa),
                    "SOL": r_poly("SOL", "ankle", qa),
                    "TA": -r_poly("TA", "ankle", qa),
                },
            }
            for joint, entries in rows.items():
                expected = np.zeros(N)
                for muscle, value in entries.items():
                    expected[idx(leg, muscle)] = value
                np.testing.assert_allclose(R[jdx(leg, joint)], expected, rtol=1e-14, atol=1e-16)
    # the example row of the brief, left hip pitch
    np.testing.assert_array_equal(
        m.moment_arm_matrix(Q0)[0, :8], [0, 0, -0.08, 0.08, 0.08, -0.08, 0, 0]
    )
    # polynomial arms at their defining angles: r(q_Mx) = r_Mx, r(q_Mn) = r_Mn
    for muscle, atts in att.items():
        for a in atts:
            if a["type"] == "cosine_polynomial":
                assert r_poly(muscle, a["joint"], a["qMx"]) == pytest.approx(a["rMx"])
                assert r_poly(muscle, a["joint"], a["qMn"]) == pytest.approx(a["rMn"])


def test_mtu_velocities_are_the_time_derivative_of_lengths():
    rng = np.random.default_rng(3)
    for q in sample_angles(rng, 5):
        qd = rng.normal(0.0, 5.0, params.N_JOINTS)
        h = 1e-6
        fd = (m.mtu_lengths(q + h * qd) - m.mtu_lengths(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(m.mtu_velocities(q, qd), fd, atol=1e-8)


def test_both_legs_use_identical_formulas():
    q = np.concatenate([Q0[:4], Q0[:4]])
    l = m.mtu_lengths(q)
    np.testing.assert_array_equal(l[:11], l[11:])
    R = m.moment_arm_matrix(q)
    np.testing.assert_array_equal(R[:4, :11], R[4:, 11:])
    assert np.all(R[:4, 11:] == 0) and np.all(R[4:, :11] == 0)


# --------------------------------------------------------------------------- integrator

DT = 1e-3
T_END = 0.8


def stimulation(t):
    """Ramp 0.01 -> 1, hold, drop to 0.01 under load, step to 0.5, drop again."""
    if t < 0.1:
        return 0.01
    if t < 0.2:
        return 0.01 + 0.99 * (t - 0.1) / 0.1
    if t < 0.35:
        return 1.0
    if t < 0.5:
        return 0.01
    if t < 0.65:
        return 0.5
    return 0.01


# one stretch-shortening trajectory per muscle: 1..3 cm at 1..2 Hz, the right leg mirrored
_k = np.arange(11) / 10.0
AMPLITUDE = np.concatenate([0.01 + 0.02 * _k, 0.03 - 0.02 * _k])
FREQUENCY = np.concatenate([1.0 + _k, 2.0 - _k])
L_MTU_MEAN = m.mtu_lengths(Q0)


def l_mtu_of(t):
    return L_MTU_MEAN + AMPLITUDE * np.sin(2 * np.pi * FREQUENCY * t)


def v_mtu_of(t):
    return AMPLITUDE * 2 * np.pi * FREQUENCY * np.cos(2 * np.pi * FREQUENCY * t)


def reference_forces(A0, l_ce0, S):
    """Continuous ODE dl_ce/dt = v_ce(A(t), l_ce, l_mtu(t)) by Radau, rtol 1e-9.

    S is the sampled (zero-order-held) stimulation the discrete block sees, so A(t) is the
    exact exponential between samples; the differences to muscle_step are its fibre-length
    integration and its linear l_mtu inside each period.
    """
    n = len(S)
    A_at = np.empty((n + 1, N))
    A_at[0] = A0
    decay = np.exp(-DT / MC.tau_act)
    for k in range(n):
        A_at[k + 1] = S[k] + (A_at[k] - S[k]) * decay

    def activation(t):
        k = min(int(t / DT), n - 1)
        return S[k] + (A_at[k] - S[k]) * np.exp(-(t - k * DT) / MC.tau_act)

    def rhs(t, y):
        return m.muscle_outputs(activation(t), y, l_mtu_of(t))[3]

    def jac(t, y):  # muscles are independent: diagonal Jacobian, one extra evaluation
        h = 1e-9
        return np.diag((rhs(t, y + h) - rhs(t, y)) / h)

    t_eval = np.arange(n + 1) * DT
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), l_ce0, method="Radau", rtol=1e-9, atol=1e-12,
                    jac=jac, t_eval=t_eval)  # fmt: skip
    assert sol.success
    return np.array(
        [m.muscle_outputs(A_at[k], sol.y[:, k], l_mtu_of(t))[0] for k, t in enumerate(t_eval)]
    )


def loaded_start(A0):
    """Isometric equilibrium (v_ce = 0) at l_mtu(0) and activation A0."""
    l_mtu0 = l_mtu_of(0.0)
    l_ce = np.empty(N)
    for i in range(N):
        def v(x, i=i):
            return single(i, A0, x, l_mtu0[i])[3]

        l_ce[i] = brentq(v, 0.3 * MC.l_opt[i], l_mtu0[i] - MC.l_slack[i], xtol=1e-15)
    return l_ce


@pytest.mark.parametrize("start", ["slack", "loaded"])
def test_stretch_and_activate_matches_reference(start, record_property):
    if start == "slack":
        A0, l_ce0 = 0.01, l_mtu_of(0.0) - m.L_SLACK
    else:
        A0 = 0.5
        l_ce0 = loaded_start(A0)
        assert np.all(m.muscle_outputs(np.full(N, A0), l_ce0, l_mtu_of(0.0))[0] > 0.05 * MC.F_max)
    n = int(round(T_END / DT))
    S = np.array([np.full(N, stimulation(k * DT)) for k in range(n)])
    F_ref = reference_forces(A0, l_ce0, S)

    A, l_ce = np.full(N, A0), l_ce0.copy()
    err = np.zeros(N)
    for k in range(n):
        t = k * DT
        A, l_ce = m.muscle_step(A, l_ce, S[k], l_mtu_of(t), v_mtu_of(t), DT, m.DEFAULT_SUBSTEPS)
        F = m.muscle_outputs(A, l_ce, l_mtu_of(t + DT))[0]
        err = np.maximum(err, np.abs(F - F_ref[k + 1]) / MC.F_max)
    assert np.all(F_ref.max(axis=0) > 0.2 * MC.F_max)  # every muscle was loaded

    worst = {name: round(100 * e, 3) for name, e in zip(params.MUSCLE_NAMES, err)}
    record_property("max_force_error_percent_Fmax", worst)
    print(f"\n[{start}] max |F - F_ref| / F_max in % (n_sub = {m.DEFAULT_SUBSTEPS}):")
    print("  " + ", ".join(f"{k} {v:.2f}" for k, v in worst.items()))
    assert err.max() <= 0.03, worst


def test_muscle_step_is_robust_at_extremes():
    """Zero and full activation, slack and over-stretched tendons, fast MTU motion:
    finite results, bracketed Newton never returns outside the physical bounds."""
    l_mtu = m.mtu_lengths(Q0)
    rng = np.random.default_rng(4)
    for _ in range(200):
        A = rng.choice([0.0, 1e-3, 0.01, 0.5, 1.0], N)
        S = rng.choice([0.0, 0.01, 1.0], N)
        l_ce = (l_mtu - m.L_SLACK) + rng.uniform(-0.3, 0.1, N) * m.L_SLACK
        v_mtu = rng.uniform(-2.0, 2.0, N)
        A1, l1 = m.muscle_step(A, l_ce, S, l_mtu, v_mtu, DT, m.DEFAULT_SUBSTEPS)
        assert np.all(np.isfinite(A1)) and np.all(np.isfinite(l1))
        # v_ce >= -v_max: the fibre cannot shorten faster than v_max over the period
        assert np.all(l1 >= l_ce - DT * m.V_MAX - 1e-12)


# --------------------------------------------------------------------------- Drake blocks


def feedthrough_table(system):
    return {
        (system.get_input_port(i).get_name(), system.get_output_port(o).get_name()):
            system.HasDirectFeedthrough(i, o)
        for i in range(system.num_input_ports())
        for o in range(system.num_output_ports())
    }  # fmt: skip


def test_geometry_block():
    geo = m.MusculoskeletalGeometry()
    ctx = geo.CreateDefaultContext()
    q, qd = Q0 + 0.05, np.linspace(-2, 2, 8)
    geo.GetInputPort("joint_state").FixValue(ctx, np.concatenate([q, qd]))
    np.testing.assert_array_equal(geo.GetOutputPort("mtu_length").Eval(ctx), m.mtu_lengths(q))
    np.testing.assert_array_equal(
        geo.GetOutputPort("mtu_velocity").Eval(ctx), m.mtu_velocities(q, qd)
    )
    R = geo.GetOutputPort("moment_arms").Eval(ctx)
    assert R.shape == (176,)
    np.testing.assert_array_equal(R.reshape(8, 22), m.moment_arm_matrix(q))
    np.testing.assert_array_equal(geo.GetOutputPort("geometry").Eval(ctx), np.concatenate([
        m.mtu_lengths(q), m.mtu_velocities(q, qd), m.moment_arm_matrix(q).ravel()]))
    assert feedthrough_table(geo) == {
        ("joint_state", "mtu_length"): True,
        ("joint_state", "mtu_velocity"): True,
        ("joint_state", "moment_arms"): True,
        ("joint_state", "geometry"): True,
    }
    assert geo.get_input_port(0).size() == 16


def test_muscle_bank_block_outputs_and_update():
    bank = m.MuscleBank()
    ctx = bank.CreateDefaultContext()
    # default state: walking initial condition, tendon slack at q0, A = 0.01 (§2.9)
    x0 = ctx.get_discrete_state_vector().value()
    assert x0.shape == (44,)
    np.testing.assert_allclose(x0[:22], 0.01)
    np.testing.assert_allclose(x0[22:], m.mtu_lengths(Q0) - m.L_SLACK)

    rng = np.random.default_rng(5)
    l_mtu = m.mtu_lengths(Q0) + rng.uniform(0.0, 0.01, N)
    v_mtu = rng.uniform(-0.3, 0.3, N)
    S = rng.uniform(0.01, 1.0, N)
    A = rng.uniform(0.01, 1.0, N)
    l_ce = m.mtu_lengths(Q0) - m.L_SLACK
    ctx.SetDiscreteState(np.concatenate([A, l_ce]))
    bank.GetInputPort("stimulation").FixValue(ctx, S)
    bank.GetInputPort("mtu_length").FixValue(ctx, l_mtu)
    bank.GetInputPort("mtu_velocity").FixValue(ctx, v_mtu)

    F, f_l, f_v, v_ce = m.muscle_outputs(A, l_ce, l_mtu)
    expected = {
        "force": F, "fiber_length": l_ce, "fiber_velocity": v_ce,
        "force_length": f_l, "force_velocity": f_v, "activation": A,
    }  # fmt: skip
    assert [bank.get_output_port(i).get_name() for i in range(bank.num_output_ports())] == list(expected) + [
        "signals", "force_midpoint"]
    # the mid-period force of the fixed trunk's torque_hold: F + h/2·dF/dt, read from mtu_velocity too
    np.testing.assert_allclose(bank.GetOutputPort("force_midpoint").Eval(ctx), m.force_midpoint(l_ce, l_mtu, v_mtu, v_ce, 1e-3),
                               rtol=1e-12)
    ft = feedthrough_table(bank)
    assert ft[("mtu_velocity", "force_midpoint")] and not ft[("mtu_velocity", "force")]
    assert not ft[("stimulation", "force_midpoint")]  # no algebraic loop through the plant's acceleration
    for name, value in expected.items():
        np.testing.assert_array_equal(bank.GetOutputPort(name).Eval(ctx), value, err_msg=name)
    np.testing.assert_array_equal(bank.GetOutputPort("signals").Eval(ctx),
                                  np.concatenate([expected[k] for k in m.SIGNALS]))
    assert np.all(F > 0)  # the stretched tendons carry load

    xd = bank.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().value()
    A1, l1 = m.muscle_step(A, l_ce, S, l_mtu, v_mtu, 1e-3, m.DEFAULT_SUBSTEPS)
    np.testing.assert_array_equal(xd, np.concatenate([A1, l1]))

    # outputs follow a change of mtu_length (cache invalidation)
    bank.GetInputPort("mtu_length").FixValue(ctx, l_mtu + 0.002)
    np.testing.assert_array_equal(
        bank.GetOutputPort("force").Eval(ctx), m.muscle_outputs(A, l_ce, l_mtu + 0.002)[0]
    )
    np.testing.assert_array_equal(bank.GetOutputPort("signals").Eval(ctx)[:22], m.muscle_outputs(A, l_ce, l_mtu + 0.002)[0])


def test_muscle_bank_period_substeps_and_initial_state():
    bank = m.MuscleBank(period=5e-4, substeps=3, initial_activation=0.02)
    ctx = bank.CreateDefaultContext()
    attr = bank.GetUniquePeriodicDiscreteUpdateAttribute()
    assert (attr.period_sec(), attr.offset_sec()) == (5e-4, 0.0)
    assert (bank.period, bank.substeps) == (5e-4, 3)
    np.testing.assert_allclose(ctx.get_discrete_state_vector().value()[:22], 0.02)

    l_mtu0 = m.mtu_lengths(Q0 - 0.1)
    bank.set_initial_state(ctx, l_mtu0)
    bank.GetInputPort("mtu_length").FixValue(ctx, l_mtu0)
    np.testing.assert_allclose(bank.GetOutputPort("activation").Eval(ctx), 0.02)
    np.testing.assert_array_equal(bank.GetOutputPort("fiber_length").Eval(ctx), l_mtu0 - m.L_SLACK)
    # tendon exactly slack: F = 0, f_v = 0, v_ce = -v_max (init_v_left/right.mat, §2.9),
    # up to the rounding of l_mtu - (l_mtu - l_slack)
    np.testing.assert_allclose(bank.GetOutputPort("force").Eval(ctx), 0.0, atol=1e-20)
    np.testing.assert_allclose(bank.GetOutputPort("force_velocity").Eval(ctx), 0.0, atol=1e-20)
    v_ce = bank.GetOutputPort("fiber_velocity").Eval(ctx)
    np.testing.assert_allclose(v_ce[:11], params.mat_file("init_v_left"), rtol=1e-14)
    np.testing.assert_allclose(v_ce[11:], params.mat_file("init_v_right"), rtol=1e-14)

    bank.set_initial_state(ctx, l_mtu0, A0=np.linspace(0.1, 0.3, 22))
    np.testing.assert_allclose(
        bank.GetOutputPort("activation").Eval(ctx), np.linspace(0.1, 0.3, 22)
    )
    S, v = np.full(N, 0.7), np.full(N, 0.1)
    bank.GetInputPort("stimulation").FixValue(ctx, S)
    bank.GetInputPort("mtu_velocity").FixValue(ctx, v)
    xd = bank.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().value()
    A1, l1 = m.muscle_step(np.linspace(0.1, 0.3, 22), l_mtu0 - m.L_SLACK, S, l_mtu0, v, 5e-4, 3)
    np.testing.assert_array_equal(xd, np.concatenate([A1, l1]))


def test_muscle_bank_feedthrough():
    """Outputs depend on the state and mtu_length only; l_ce and A on the state only; the mid-period
    force (the fixed trunk's torque_hold option) also on mtu_velocity, never on the stimulation."""
    bank = m.MuscleBank()
    on_length = {"force", "fiber_velocity", "force_length", "force_velocity", "signals", "force_midpoint"}
    expected = {}
    for u in ("stimulation", "mtu_length", "mtu_velocity"):
        for y in ("force", "fiber_length", "fiber_velocity", "force_length", "force_velocity",
                  "activation", "signals", "force_midpoint"):  # fmt: skip
            expected[(u, y)] = (u == "mtu_length" and y in on_length) or (u == "mtu_velocity" and y == "force_midpoint")
    assert feedthrough_table(bank) == expected


def test_torque_block():
    tq = m.MuscleTorques()
    ctx = tq.CreateDefaultContext()
    q = Q0 - 0.2
    F = np.linspace(0.0, 3000.0, N)
    tq.GetInputPort("moment_arms").FixValue(ctx, m.moment_arm_matrix(q).ravel())
    tq.GetInputPort("force").FixValue(ctx, F)
    tau = tq.GetOutputPort("joint_torque").Eval(ctx)
    R = m.moment_arm_matrix(q)
    # to rounding: the summation order is the kernel's, so allow 1e-14 of the summed |terms|
    np.testing.assert_allclose(tau, R @ F, rtol=1e-14, atol=1e-14 * np.max(np.abs(R) @ F))
    # §3.2 hip-pitch and hip-roll equations written out for the left leg
    Fl = dict(zip(params.MUSCLES, F[:11]))
    assert tau[0] == pytest.approx(
        -0.08 * Fl["HFL"] + 0.08 * Fl["GLU"] + 0.08 * Fl["HAM"] - 0.08 * Fl["RF"]
    )
    assert tau[1] == pytest.approx(0.06 * Fl["HAB"] - 0.03 * Fl["HAD"])
    assert feedthrough_table(tq) == {
        ("moment_arms", "joint_torque"): True,
        ("force", "joint_torque"): True,
    }


def test_blocks_in_a_diagram_follow_the_kernels():
    """Geometry -> bank -> torques, constant posture and stimulation, simulated 20 ms."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    q, qd = Q0 + 0.02, np.zeros(8)
    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(np.concatenate([q, qd])))
    stim = builder.AddSystem(ConstantVectorSource(np.full(N, 0.6)))
    geo = builder.AddNamedSystem("geometry", m.MusculoskeletalGeometry())
    bank = builder.AddNamedSystem("muscles", m.MuscleBank())
    tq = builder.AddNamedSystem("torques", m.MuscleTorques())
    builder.Connect(state.get_output_port(), geo.GetInputPort("joint_state"))
    builder.Connect(stim.get_output_port(), bank.GetInputPort("stimulation"))
    builder.Connect(geo.GetOutputPort("mtu_length"), bank.GetInputPort("mtu_length"))
    builder.Connect(geo.GetOutputPort("mtu_velocity"), bank.GetInputPort("mtu_velocity"))
    builder.Connect(geo.GetOutputPort("moment_arms"), tq.GetInputPort("moment_arms"))
    builder.Connect(bank.GetOutputPort("force"), tq.GetInputPort("force"))
    builder.ExportOutput(tq.GetOutputPort("joint_torque"), "joint_torque")
    diagram = builder.Build()

    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    bank_ctx = bank.GetMyMutableContextFromRoot(ctx)
    l_mtu = m.mtu_lengths(Q0)  # tendon slack at q0, stretched at q
    bank.set_initial_state(bank_ctx, l_mtu)
    sim.AdvanceTo(0.0205)  # updates at t = 0, 1, ..., 20 ms

    A, l_ce = np.full(N, 0.01), l_mtu - m.L_SLACK
    l_now = m.mtu_lengths(q)
    for _ in range(21):
        A, l_ce = m.muscle_step(A, l_ce, np.full(N, 0.6), l_now, np.zeros(N), 1e-3, 1)
    np.testing.assert_allclose(bank_ctx.get_discrete_state_vector().value(),
                               np.concatenate([A, l_ce]), rtol=1e-13)  # fmt: skip
    F = m.muscle_outputs(A, l_ce, l_now)[0]
    np.testing.assert_allclose(
        diagram.GetOutputPort("joint_torque").Eval(ctx), m.moment_arm_matrix(q) @ F, rtol=1e-12
    )
