"""The fused walking controller (walker.fused) against the block diagram it replaces (walker.diagrams)."""
import numpy as np
import pytest

from walker import fused as F
from walker.studies import walking as W
from walker.model.scenario import ScenarioError, load_scenario


def _scenario(controller, extra=()):
    overrides = list(W.load_params_file(W.DEFAULT_PARAM_SET).items()) + [("controller", controller)] + list(extra)
    return load_scenario(W.WalkScenario, None, overrides)


@pytest.fixture(scope="module")
def one_second():
    """The first second of the default walk (default parameter set, TAMSI, 1 ms) with each controller."""
    out = {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller))
        sim.AdvanceTo(1.0)
        ctx = sim.get_context()
        out[controller] = (wd, ctx, {k: lg.FindLog(ctx).data().T.copy() for k, lg in wd.loggers.items()})
    return out


def test_fused_controller_reproduces_the_block_diagram_over_the_first_second(one_second):
    """Same trajectories to 1e-9: plant state and every logged controller signal, at every 1-ms sample."""
    (wd, _, block), (_, _, fused) = one_second["block_diagram"], one_second["fused"]
    assert set(block) == set(fused)
    for name in block:
        assert block[name].shape == fused[name].shape == (1001, block[name].shape[1]), name
        np.testing.assert_allclose(fused[name], block[name], rtol=0, atol=1e-9, err_msg=name)
    # the second is not trivial: the FSM passes early/late right swing and the left swing begins
    # (heel strike of the right foot), the muscles work, the trunk moves on
    assert set(np.unique(block["fsm_state"])) >= {0.0, 1.0, 2.0}
    assert block["muscle_force"].max() > 500.0
    x = block["plant_state"][:, wd.body.trunk.floating_positions_start() + 4]  # trunk x: Drake world = model forward
    assert x[-1] - x[0] > 1.0  # at ~1.3 m/s


def test_fused_controller_state_equals_the_block_states_after_one_second(one_second):
    """The packed state (STATE_LAYOUT) holds what the blocks hold: muscles, filters, planner, stance buffers."""
    (wd, ctx, _), (fd, fctx, _) = one_second["block_diagram"], one_second["fused"]
    c = fd.controller.state(fd.controller.GetMyContextFromRoot(fctx))
    diagram = wd.diagram

    def state(system, group=0):
        return system.GetMyContextFromRoot(ctx).get_discrete_state(group).get_value()

    L = F.STATE_LAYOUT

    def part(name):
        o, n = L[name]
        return c[o:o + n]

    np.testing.assert_allclose(part("muscles"), state(wd.core.muscles), rtol=0, atol=1e-9)
    np.testing.assert_allclose(part("stretch_reflex"), state(wd.core.reflex), rtol=0, atol=1e-9)
    np.testing.assert_allclose(part("planner"), state(wd.core.planner, 0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(part("state_estimate"), state(wd.core.estimate), rtol=0, atol=1e-9)
    np.testing.assert_allclose(part("balance"), state(wd.balance), rtol=0, atol=1e-9)
    np.testing.assert_allclose(part("fsm")[:3], state(wd.fsm, 0), rtol=0, atol=1e-9)
    nb = fd.controller.stance_buffer_size
    for k, leg in enumerate(("left", "right")):
        buf = state(diagram.GetSubsystemByName("spinal").GetSubsystemByName(f"stance_reflexes_{leg}"))
        np.testing.assert_allclose(c[F.C_STANCE + k * nb:F.C_STANCE + (k + 1) * nb], buf, rtol=0, atol=1e-9)
    # and the internal model's signals at that instant
    w = fd.controller.signals_port.Eval(fd.controller.GetMyContextFromRoot(fctx))
    o, n = F.SIGNAL_LAYOUT["desired_torque"]
    tau = wd.core.inv_dyn.GetOutputPort("joint_torque").Eval(wd.core.inv_dyn.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(w[o:o + n], tau, rtol=0, atol=1e-9)
    o, n = F.SIGNAL_LAYOUT["descending_command"]
    u = wd.core.inv_mus.GetOutputPort("descending_command").Eval(wd.core.inv_mus.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(w[o:o + n], u, rtol=0, atol=1e-9)


def test_the_second_process_of_a_first_run_compiles_what_the_walk_calls(one_second):
    """walker.fused.PARALLEL_COMPILE (compiled by a second process on a first run) holds the argument
    types the walk's Drake callbacks give the kernels: else its work would be lost and the first run
    compile them again."""
    assert one_second["fused"][1].get_time() == 1.0
    assert F.PARALLEL_COMPILE[-1][0] is F.fused_update_into
    # the callees' types are seen when fused_signals_into was compiled in this process (not loaded from
    # the disk cache whole): so after every kernel edit, the sources' digest being new
    compiled_here = sum(F.fused_signals_into.stats.cache_misses.values()) > 0
    for kernel, sig in F.PARALLEL_COMPILE:
        if kernel is F.fused_update_into or compiled_here:
            assert tuple(sig) in [tuple(s) for s in kernel.signatures], (kernel.py_func.__name__, kernel.signatures)


def test_controller_is_a_scenario_choice_with_clear_errors():
    assert W.WalkScenario().controller == "fused"
    assert _scenario("block_diagram").controller == "block_diagram"
    with pytest.raises(ScenarioError, match="controller"):
        load_scenario(W.WalkScenario, None, ["controller=simulink"])
    with pytest.raises(ScenarioError, match="force_distribution = nnls needs controller = block_diagram"):
        load_scenario(W.WalkScenario, None, ["force_distribution=nnls"])
    assert load_scenario(W.WalkScenario, None, ["force_distribution=nnls", "controller=block_diagram"]).force_distribution == "nnls"


def test_walk_cli_accepts_both_controllers(tmp_path):
    import json

    from walker.cli import main

    for controller in ("block_diagram", "fused"):
        out = tmp_path / controller
        assert main(["walk", "--duration", "0.3", "--out", str(out), "--no-replay", "--set", f"controller={controller}",
                     "--set", "steady_after_s=0.0"]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["fell"] is False and s["duration_s"] == pytest.approx(0.3)
    # the same walk either way
    a, b = (json.loads((tmp_path / c / "summary.json").read_text())["distance_m"] for c in ("block_diagram", "fused"))
    assert a == pytest.approx(b, abs=1e-9)


def test_fused_controller_reproduces_the_block_diagram_with_the_obstacle_override():
    """The eq. (24) override (walker.supraspinal.obstacle) in both forms: step 1 (the first left swing,
    from the right heel strike at ~0.5 s) over a 0.25-m box, trail step 2 (right) too; over the first
    second the two controllers agree to 1e-9 and the target is eq. (24)'s in that early swing only."""
    from walker.supraspinal.obstacle import eq24_targets, override_vector

    ov = override_vector(1, "over", 0.30)
    logs = {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller), obstacle_override=ov)
        sim.AdvanceTo(1.0)
        logs[controller] = {k: lg.FindLog(sim.get_context()).data().T.copy() for k, lg in wd.loggers.items()}
    for name in logs["block_diagram"]:
        np.testing.assert_allclose(logs["fused"][name], logs["block_diagram"][name], rtol=0, atol=1e-9, err_msg=name)
    fsm, tgt = logs["fused"]["fsm_state"][:, 0], logs["fused"]["target"]
    early_left = fsm == 2.0  # early left swing = step 1's early swing within the first second
    early_s = 0.6 * _scenario("fused").step_duration_s  # StepDur·0.6 of the parameter set
    assert abs(early_left.sum() - round(early_s / 1e-3)) <= 1  # one early swing of 1-ms samples
    hp, _, k, a = eq24_targets("over", 0.30)
    np.testing.assert_array_equal(tgt[early_left][:, [0, 2, 3]], np.tile([hp, k, a], (early_left.sum(), 1)))
    assert not np.any(np.isclose(tgt[~early_left][:, 0], hp))  # elsewhere the balance law's hip target


def test_fused_controller_reproduces_the_block_diagram_with_the_heading_control_on(one_second):
    """The direction control (walker.supraspinal.heading) in both controllers: 1 s toward a heading 30 deg to the
    left with a zero band, so the offset is on from the start; same trajectories to 1e-9, and the hip-roll target
    differs from the walk without it by the offset."""
    from walker.supraspinal.heading import LEFT_TURN_LATERAL

    extra = [("heading_offset_rad", 0.1), ("heading_band_deg", 0.0), ("heading_target_deg", 30.0)]
    logs = {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller, extra))
        assert (wd.heading is not None) if controller == "block_diagram" else True
        sim.AdvanceTo(1.0)
        ctx = sim.get_context()
        logs[controller] = {k: lg.FindLog(ctx).data().T.copy() for k, lg in wd.loggers.items()}
    for name in logs["block_diagram"]:
        np.testing.assert_allclose(logs["fused"][name], logs["block_diagram"][name], rtol=0, atol=1e-9, err_msg=name)
    # at t = 0 (same state as the walk without it) the right swing leg's hip-roll target is moved by σ·0.1
    off = one_second["fused"][2]["target"]
    on = logs["fused"]["target"]
    assert on[0, 5] - off[0, 5] == pytest.approx(LEFT_TURN_LATERAL * 0.1, abs=1e-12)
    np.testing.assert_array_equal(np.delete(on[0], 5), np.delete(off[0], 5))
    assert not np.array_equal(logs["fused"]["plant_state"], one_second["fused"][2]["plant_state"])


def test_fused_controller_reproduces_the_block_diagram_with_the_late_swing_horizon_and_step_timing_on():
    """The two swing-timing extensions of issue 10 in both controllers, 1 s with a short step duration (0.4 s:
    early swing 0.24 s, a 0.16-s late-swing plan): the late swing that does not freeze (a 0.05-s horizon,
    walker.supraspinal.minjerk.receding_update) and the XcoM step timing (T_min 0.15 s, a band [0, 0.08] m
    narrower than the unperturbed ξ, walker.supraspinal.step_timing). Same trajectories to 1e-9; an early
    swing ends before 0.24 s, and after a late-swing plan's end the swing leg is commanded (as built: 0)."""
    extra = [("step_duration_s", 0.4), ("late_swing_horizon_s", 0.05), ("step_timing_min_s", 0.15),
             ("step_timing_lo_m", 0.0), ("step_timing_hi_m", 0.08)]
    logs = {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller, extra))
        sim.AdvanceTo(1.0)
        ctx = sim.get_context()
        logs[controller] = {k: lg.FindLog(ctx).data().T.copy() for k, lg in wd.loggers.items()}
    for name in logs["block_diagram"]:
        np.testing.assert_allclose(logs["fused"][name], logs["block_diagram"][name], rtol=0, atol=1e-9, err_msg=name)
    fsm, dacc = logs["fused"]["fsm_state"][:, 0], logs["fused"]["desired_acceleration"]
    k_change = np.flatnonzero(np.diff(fsm) != 0) + 1  # first sample in the new state
    durations = {(int(fsm[a]), round((b - a) * 1e-3, 3)) for a, b in zip(k_change[:-1], k_change[1:])}
    early = [d for s, d in durations if s % 2 == 0]
    assert early and min(early) < 0.24 - 1e-6 and min(early) >= 0.15 - 1e-6, durations
    entry = np.maximum.accumulate(np.where(np.diff(fsm, prepend=fsm[0]) != 0, np.arange(len(fsm)), 0)) * 1e-3
    t = np.arange(len(fsm)) * 1e-3
    past = (fsm % 2 == 1) & (t - entry > 0.4 * 0.4 + 2e-3)  # late swing, past its plan
    assert past.sum() > 10
    swing = np.where(fsm[past, None] == 1, dacc[past][:, 4:], dacc[past][:, :4])  # state 1: right leg swings
    assert np.all(np.abs(swing).max(axis=1) > 0.0)
    for key, value, match in (("late_swing_horizon_s", 0.01, "late_swing_horizon_s"),
                              ("step_timing_min_s", 0.35, "step_timing_min_s")):
        with pytest.raises(ScenarioError, match=match):
            _scenario("fused", [(key, value)])


@pytest.mark.parametrize("tau", [0.0, 0.4])
def test_fused_controller_reproduces_the_block_diagram_with_the_proportional_heading_law(one_second, tau):
    """The proportional direction-control option in both controllers, with the turn rate sensed (tau = 0) and
    filtered (DER_tau, a state): 1 s toward 30 deg left, gains large enough that the offset saturates and the
    damping acts; same trajectories to 1e-9, same filter state, and at t = 0 the right swing leg's hip-roll target
    is moved by sigma * clip(K e, sat) (psi(0) = the initial heading, rate 0)."""
    from walker.supraspinal.heading import LEFT_TURN_LATERAL, initial_heading

    K, Kr, sat = 0.2, 0.5, 0.06
    extra = [("heading_offset_rad", sat), ("heading_law", "proportional"), ("heading_gain", K),
             ("heading_rate_gain", Kr), ("heading_rate_tau_s", tau), ("heading_target_deg", 30.0)]
    logs, ctxs = {}, {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller, extra))
        sim.AdvanceTo(1.0)
        ctx = sim.get_context()
        ctxs[controller] = (wd, ctx)
        logs[controller] = {k: lg.FindLog(ctx).data().T.copy() for k, lg in wd.loggers.items()}
    for name in logs["block_diagram"]:
        np.testing.assert_allclose(logs["fused"][name], logs["block_diagram"][name], rtol=0, atol=1e-9, err_msg=name)
    wd, ctx = ctxs["block_diagram"]
    fd, fctx = ctxs["fused"]
    c = fd.controller.state(fd.controller.GetMyContextFromRoot(fctx))
    if tau > 0.0:
        x = wd.heading.GetMyContextFromRoot(ctx).get_discrete_state(0).get_value()[0]
        assert c[F.C_HEAD] == pytest.approx(x, abs=1e-12) and c[F.C_HEAD] != initial_heading()
    off, on = one_second["fused"][2]["target"], logs["fused"]["target"]
    want = min(K * (np.radians(30.0) - initial_heading()), sat)  # 0.1057 saturates at 0.06
    assert on[0, 5] - off[0, 5] == pytest.approx(LEFT_TURN_LATERAL * want, abs=1e-12)
    np.testing.assert_array_equal(np.delete(on[0], 5), np.delete(off[0], 5))


@pytest.mark.parametrize("frame", ["com_velocity", "filtered_hips", "limited_hips"])
def test_fused_controller_reproduces_the_block_diagram_with_the_balance_frame_on(one_second, frame):
    """The balance law's frame (walker.sensors.balance_frame, an extension) in both controllers: 1 s with a
    0.3-s frame filter (limited_hips: bound 2°, so that it acts); same trajectories to 1e-9, the frame state
    equals the block's, and the law's targets differ from the walk in the hips' frame (the option acts) while
    the first sample is the same state."""
    from walker.sensors.balance_frame import BalanceFrame

    extra = [("balance_frame", frame), ("balance_frame_tau_s", 0.3), ("balance_frame_max_yaw_deg", 2.0)]
    logs, states = {}, {}
    for controller in ("block_diagram", "fused"):
        wd, sim = W.make_simulator(_scenario(controller, extra))
        sim.AdvanceTo(1.0)
        ctx = sim.get_context()
        logs[controller] = {k: lg.FindLog(ctx).data().T.copy() for k, lg in wd.loggers.items()}
        if controller == "block_diagram":
            block = wd.layers["sensors"].GetSubsystemByName("balance_frame")
            assert isinstance(block, BalanceFrame)
            states[controller] = block.GetMyContextFromRoot(ctx).get_discrete_state(0).get_value().copy()
        else:
            c = wd.controller.state(wd.controller.GetMyContextFromRoot(ctx))
            o, n = F.STATE_LAYOUT["balance_frame"]
            states[controller] = c[o:o + n]
    for name in logs["block_diagram"]:
        np.testing.assert_allclose(logs["fused"][name], logs["block_diagram"][name], rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(states["fused"], states["block_diagram"], rtol=0, atol=1e-9)
    off = one_second["fused"][2]
    np.testing.assert_array_equal(logs["fused"]["plant_state"][0], off["plant_state"][0])
    assert np.abs(logs["fused"]["target"] - off["target"]).max() > 1e-4
