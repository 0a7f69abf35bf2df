"""Minimum-jerk kernels and the online planner block (MODEL_SPEC §6.4)."""
import numpy as np
import pytest

from walker.supraspinal import minjerk
from walker.model.params import N_JOINTS
from walker.supraspinal.planner import ACCEL_LIMIT, MinimumJerkPlanner


def test_quintic_meets_all_six_boundary_conditions():
    rng = np.random.default_rng(1)
    x0, v0, a0, xT, vT, aT = rng.normal(size=(6, 8))
    T = 0.37
    a3, a4, a5 = minjerk.coefficients(x0, v0, a0, xT, vT, aT, T)
    x, v, a, _ = minjerk.evaluate(x0, v0, a0, a3, a4, a5, np.array([0.0, T]))
    np.testing.assert_allclose(x[0], x0, atol=1e-12)
    np.testing.assert_allclose(v[0], v0, atol=1e-12)
    np.testing.assert_allclose(a[0], a0, atol=1e-12)
    np.testing.assert_allclose(x[1], xT, atol=1e-10)
    np.testing.assert_allclose(v[1], vT, atol=1e-10)
    np.testing.assert_allclose(a[1], aT, atol=1e-9)


def test_quintic_equals_the_pseudo_inverse_solution_of_the_model():
    """MODEL_SPEC §6.4: the model solves [[T³,T⁴,T⁵],[3T²,4T³,5T⁴],[6T,12T²,20T³]] a = Δ."""
    x0, v0, a0, xT, vT, aT, T = 0.2, -1.0, 3.0, 1.1, 20.0, 100.0, 0.21
    d = np.array([xT - x0 - v0 * T - 0.5 * a0 * T**2, vT - v0 - a0 * T, aT - a0])
    M = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
    expected = np.linalg.pinv(M) @ d
    got = np.array(minjerk.coefficients(np.array([x0]), np.array([v0]), np.array([a0]), np.array([xT]), np.array([vT]), np.array([aT]), T))[:, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-9)


def test_rest_to_rest_profile_is_the_classic_minimum_jerk():
    """x(τ) = x0 + (xT − x0)(10τ³ − 15τ⁴ + 6τ⁵) (Flash & Hogan 1985)."""
    t = np.linspace(0, 0.5, 11)
    x, v, _ = minjerk.trajectory([0.0], [2.0], 0.5, t)
    tau = t / 0.5
    np.testing.assert_allclose(x[:, 0], 2.0 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5), atol=1e-12)
    assert v[0, 0] == pytest.approx(0) and v[-1, 0] == pytest.approx(0, abs=1e-12)
    assert v[5, 0] == pytest.approx(1.875 * 2.0 / 0.5)  # peak velocity 15/8 · Δx/T


def _update(system, ctx):
    """Apply one periodic discrete update in place."""
    ctx.get_mutable_discrete_state().SetFrom(system.EvalUniquePeriodicDiscreteUpdate(ctx))


def _run_planner_on_double_integrator(T=0.5, h=1e-3, target=1.0, x0=0.0, integration="explicit"):
    """Close the planner around a perfect joint (q̈ = desired acceleration)."""
    planner = MinimumJerkPlanner(period=h, integration=integration)
    ctx = planner.CreateDefaultContext()
    q = np.full(N_JOINTS, x0)
    qd = np.zeros(N_JOINTS)
    qdd = np.zeros(N_JOINTS)
    tgt = np.zeros(3 * N_JOINTS)
    tgt[:N_JOINTS] = target
    planner.GetInputPort("target").FixValue(ctx, tgt)
    planner.GetInputPort("phase").FixValue(ctx, [0.0, T])
    planner.GetInputPort("swing_mask").FixValue(ctx, np.ones(N_JOINTS))
    traj = []
    n = int(round(T / h))
    for k in range(n):
        planner.GetInputPort("joint_state").FixValue(ctx, np.concatenate([q, qd]))
        planner.GetInputPort("joint_acceleration").FixValue(ctx, qdd)
        a = planner.GetOutputPort("desired_acceleration").Eval(ctx).copy()
        # plant: exact integration of a held acceleration over one period
        q = q + qd * h + 0.5 * a * h * h
        qd = qd + a * h
        qdd = a
        traj.append(q[0])
        _update(planner, ctx)
        ctx.SetTime((k + 1) * h)
    return np.array(traj), planner, ctx


def test_planner_drives_a_perfect_joint_along_the_minimum_jerk_path_to_the_target():
    T, h = 0.5, 1e-3
    traj, _, _ = _run_planner_on_double_integrator(T, h)
    t = (np.arange(len(traj)) + 1) * h
    x_plan, _, _ = minjerk.trajectory([0.0], [1.0], T, t)
    # reaches the target within 1 % of the movement amplitude...
    assert abs(traj[-1] - 1.0) < 0.01
    # ...along the nominal minimum-jerk path (one-period lag of the discrete loop allowed)
    assert np.max(np.abs(traj - x_plan[:, 0])) < 0.02


def test_planner_output_is_masked_and_zero_after_the_phase_expires():
    traj, planner, ctx = _run_planner_on_double_integrator(T=0.1)
    # after T the timer has expired: commanded acceleration is zero
    _update(planner, ctx)
    np.testing.assert_array_equal(planner.GetOutputPort("desired_acceleration").Eval(ctx), np.zeros(N_JOINTS))
    planner2 = MinimumJerkPlanner()
    c2 = planner2.CreateDefaultContext()
    tgt = np.zeros(24)
    tgt[:8] = 1.0
    for name, v in (("joint_state", np.zeros(16)), ("joint_acceleration", np.zeros(8)), ("target", tgt), ("phase", [3.0, 0.5])):
        planner2.GetInputPort(name).FixValue(c2, v)
    mask = np.array([1, 1, 1, 1, 0, 0, 0, 0.0])
    planner2.GetInputPort("swing_mask").FixValue(c2, mask)
    _update(planner2, c2)
    a = planner2.GetOutputPort("desired_acceleration").Eval(c2)
    assert np.all(a[:4] > 0) and np.all(a[4:] == 0)
    # first update of a phase: a = h · 6 a3 with a3 = 10 Δ0 / T³
    assert a[0] == pytest.approx(1e-3 * 6 * 10 * 1.0 / 0.5**3)


def test_planner_saturates_at_2000():
    planner = MinimumJerkPlanner()
    ctx = planner.CreateDefaultContext()
    tgt = np.zeros(24)
    tgt[:8] = 1e6
    for name, v in (("joint_state", np.zeros(16)), ("joint_acceleration", np.zeros(8)), ("target", tgt), ("phase", [0.0, 0.5]),
                    ("swing_mask", np.ones(8))):
        planner.GetInputPort(name).FixValue(ctx, v)
    _update(planner, ctx)
    np.testing.assert_array_equal(planner.GetOutputPort("desired_acceleration").Eval(ctx), np.full(8, ACCEL_LIMIT))


def test_planner_freezes_below_30_ms_and_resets_on_a_new_phase():
    h = 1e-3
    s = np.zeros(minjerk.STATE_SIZE)
    s[minjerk.I_PHASE] = 0
    s[minjerk.I_TE] = 0.475  # T = 0.025 < 0.03 → frozen coefficients
    s[minjerk.I_A3], s[minjerk.I_A4], s[minjerk.I_A5] = 1.0, 2.0, 3.0
    z = np.zeros(8)
    nxt = minjerk.planner_update(s, z, z, z, z + 5, z, z, 0.0, 0.5, h, 0.03)
    tp = 0.03 - 0.025
    j = 6 * 1.0 + 24 * 2.0 * tp + 60 * 3.0 * tp**2
    np.testing.assert_allclose(nxt[minjerk.I_ACC], h * j)
    np.testing.assert_allclose(nxt[minjerk.I_A3], 1.0)  # not re-planned
    s[minjerk.I_ACC] = 7.0
    new = minjerk.planner_update(s, z, z, z, z, z, z, 1.0, 0.5, h, 0.03)
    assert new[minjerk.I_PHASE] == 1.0 and new[minjerk.I_TE] == pytest.approx(h)
    np.testing.assert_allclose(new[minjerk.I_ACC], 0.0)  # target = state → zero jerk after the reset


def test_planner_output_has_no_direct_feedthrough():
    planner = MinimumJerkPlanner()
    out = planner.GetOutputPort("desired_acceleration").get_index()
    for i in range(planner.num_input_ports()):
        assert not planner.HasDirectFeedthrough(i, out)


def test_implicit_planner_commands_the_updated_integrator_without_the_one_period_latency():
    """integration="implicit": the command held over [t_k, t_k+h] is the integrator after this
    period's update (jerk planned from the state at t_k), i.e. the explicit planner's next output."""
    imp, exp_ = MinimumJerkPlanner(integration="implicit"), MinimumJerkPlanner()
    out = imp.GetOutputPort("desired_acceleration").get_index()
    names = [imp.get_input_port(i).get_name() for i in range(imp.num_input_ports())]
    fed = {n for i, n in enumerate(names) if imp.HasDirectFeedthrough(i, out)}
    assert {"joint_state", "joint_acceleration", "target", "phase"} <= fed
    rng = np.random.default_rng(3)
    ctxs = [p.CreateDefaultContext() for p in (imp, exp_)]
    tgt = np.concatenate([rng.normal(size=8), np.zeros(16)])
    for k in range(5):
        js, qdd = rng.normal(size=16) * 0.1, rng.normal(size=8)
        for p, c in zip((imp, exp_), ctxs):
            for name, v in (("joint_state", js), ("joint_acceleration", qdd), ("target", tgt), ("phase", [0.0, 0.5]),
                            ("swing_mask", np.ones(8))):
                p.GetInputPort(name).FixValue(c, v)
        a_imp = imp.GetOutputPort("desired_acceleration").Eval(ctxs[0]).copy()
        for p, c in zip((imp, exp_), ctxs):
            _update(p, c)
        np.testing.assert_array_equal(a_imp, exp_.GetOutputPort("desired_acceleration").Eval(ctxs[1]))
    with pytest.raises(ValueError, match="explicit, implicit"):
        MinimumJerkPlanner(integration="trapezoidal")



def test_receding_plan_past_the_end_integrates_the_closed_form_jerk():
    """Past the plan's end with a horizon T_h (late swing that does not freeze): one update adds
    h · 6 a3(T_h) = h (60 e/T_h³ − 36 q̇/T_h² − 9 q̈/T_h) for a target at rest, e = θ̃ − q, onto the
    integrator as it stands; as built (horizon 0) the frozen plan is integrated and the command is 0."""
    h, Th, T_tot = 1e-3, 0.05, 0.2
    s = np.zeros(minjerk.STATE_SIZE)
    s[minjerk.I_PHASE] = 3.0
    s[minjerk.I_TE] = T_tot  # the plan has expired
    s[minjerk.I_ACC] = 4.0
    s[minjerk.I_A3], s[minjerk.I_A4], s[minjerk.I_A5] = 1.0, 2.0, 3.0
    q, qd, qdd = np.full(8, 0.1), np.full(8, -0.5), np.full(8, 4.0)
    tgt = np.full(8, 0.6)
    z = np.zeros(8)
    mask = np.ones(8)
    nxt, acc = minjerk.planner_step(s, np.concatenate([q, qd]), qdd, np.concatenate([tgt, z, z]), 3.0, T_tot, h, 0.03,
                                    mask, ACCEL_LIMIT, Th)
    jerk = 60 * (0.6 - 0.1) / Th**3 - 36 * (-0.5) / Th**2 - 9 * 4.0 / Th
    np.testing.assert_allclose(nxt[minjerk.I_ACC], 4.0 + h * jerk, rtol=1e-12)
    np.testing.assert_allclose(acc, 4.0 + h * jerk, rtol=1e-12)
    assert nxt[minjerk.I_TE] == pytest.approx(T_tot + h)
    built, acc0 = minjerk.planner_step(s, np.concatenate([q, qd]), qdd, np.concatenate([tgt, z, z]), 3.0, T_tot, h, 0.03,
                                       mask, ACCEL_LIMIT)
    np.testing.assert_array_equal(acc0, z)
    np.testing.assert_allclose(built[minjerk.I_A3], 1.0)  # frozen, not re-planned


def _perfect_joint(planner, schedule, h=1e-3, early=0.0):
    """Close ``planner`` around a perfect joint (q̈ = command, exact over a period) with the target of
    ``schedule(t)``; phase id 0 of duration 0.1 s (late swing unless ``early``). Returns times, q, command (joint 0)."""
    ctx = planner.CreateDefaultContext()
    q, qd, qdd = np.zeros(N_JOINTS), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
    planner.GetInputPort("phase").FixValue(ctx, [0.0, 0.1])
    planner.GetInputPort("swing_mask").FixValue(ctx, np.ones(N_JOINTS))
    if planner.HasInputPort("early"):  # the horizon's input: late swing
        planner.GetInputPort("early").FixValue(ctx, [early])
    ts, qs, cmd = [], [], []
    for k in range(400):
        t = k * h
        tgt = np.zeros(3 * N_JOINTS)
        tgt[:N_JOINTS] = schedule(t)
        planner.GetInputPort("target").FixValue(ctx, tgt)
        planner.GetInputPort("joint_state").FixValue(ctx, np.concatenate([q, qd]))
        planner.GetInputPort("joint_acceleration").FixValue(ctx, qdd)
        a = planner.GetOutputPort("desired_acceleration").Eval(ctx).copy()
        ts.append(t), qs.append(q[0]), cmd.append(a[0])
        q, qd, qdd = q + qd * h + 0.5 * a * h * h, qd + a * h, a
        _update(planner, ctx)
        ctx.SetTime((k + 1) * h)
    return np.array(ts), np.array(qs), np.array(cmd)


def test_late_swing_horizon_moves_the_joint_to_a_target_that_changes_after_the_plan():
    """A 0.1-s plan to 1 rad, then the (balance) target moves to 1.5 rad with the foot still up: as
    built the command is 0 after 0.1 s and the joint coasts; with a 0.05-s horizon it follows
    x''' = 60 e/T_h³ − 36 ẋ/T_h² − 9 ẍ/T_h (poles (−3.64, −2.68 ± 3.05i)/T_h) to 1.5 rad. Before
    the plan's end, and in early swing, both are the same planner."""
    from scipy.linalg import expm

    Th = 0.05
    target = lambda t: 1.0 if t < 0.1 - 1e-9 else 1.5  # noqa: E731
    t, q0, a0 = _perfect_joint(MinimumJerkPlanner(), target)
    _, q1, a1 = _perfect_joint(MinimumJerkPlanner(horizon=Th), target)
    during = t <= 0.1 + 1e-9
    np.testing.assert_array_equal(q1[during], q0[during])
    assert abs(q0[during][-1] - 1.0) < 0.02
    # as built: zero command after the plan, the joint coasts at the velocity it has (here away from 1.5 rad)
    late = t > 0.1 + 1.5e-3
    assert np.all(a0[late] == 0.0) and np.allclose(np.diff(q0[late], 2), 0.0, atol=1e-12) and abs(q0[-1] - 1.5) > 0.4
    assert abs(q1[-1] - 1.5) < 0.005  # 6 T_h after the jump
    # the continuous closed loop from the state at the plan's end (error e = x − 1.5)
    A = np.array([[0, 1, 0], [0, 0, 1], [-60 / Th**3, -36 / Th**2, -9 / Th]])
    k0 = int(np.flatnonzero(during)[-1])
    h = 1e-3
    x0 = np.array([q1[k0] - 1.5, (q1[k0 + 1] - q1[k0 - 1]) / (2 * h), 0.0])
    after = t > t[k0]
    pred = np.array([(expm(A * (tk - t[k0])) @ x0)[0] + 1.5 for tk in t[after]])
    # the discrete loop (1-ms latency, Euler jerk) against the continuous law: within 3 % of the 0.5-rad step
    assert np.max(np.abs(q1[after] - pred)) < 0.015
    # in early swing the option is off: the as-built planner
    _, q2, a2 = _perfect_joint(MinimumJerkPlanner(horizon=Th), target, early=1.0)
    np.testing.assert_array_equal(q2, q0)
    assert not MinimumJerkPlanner().HasInputPort("early")
    with pytest.raises(ValueError, match="horizon"):
        MinimumJerkPlanner(horizon=0.01)
