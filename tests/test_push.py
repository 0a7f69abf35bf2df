"""Push recovery: the pulse's physics, the restored-context trials, the protocol logic, the scenario."""
import numpy as np
import pytest

from walker.studies.push import (
    PushScenario, over_onsets, recovery_band, step_measures, steps_to_recover, threshold_search,
)
from walker.body.perturbation import push_direction
from walker.model.scenario import ScenarioError, load_scenario

G = 9.81


def _walker(controller="block_diagram", **kw):
    from pydrake.systems.analysis import Simulator

    from walker.diagrams import build_walker
    from walker.fused import build_fused_walker

    wd = (build_walker if controller == "block_diagram" else build_fused_walker)(push=True, **kw)
    sim = Simulator(wd.diagram)
    wd.initialize(sim.get_mutable_context())
    sim.Initialize()
    return wd, sim


def test_pulse_changes_linear_momentum_by_its_impulse():
    """Walker in the air (no ground force): every plant step changes the whole body's linear
    momentum by (F + m g) h, F = the pulse during its 200 steps only.

    The muscles and joint stops act through the joint coordinates (internal forces). In the
    discrete plant's step, m [J(q_n)(v_{n+1} − v_n)/h + J̇(q_n, v_n) v_n] = F_n + m g, with J the
    COM Jacobian (the momentum balance of the step, exact up to round-off); summed over the run
    it is the impulse. A pulse of the wrong length (one step = 1.5 mN s here), size or frame fails."""
    from pydrake.math import RotationMatrix
    from pydrake.multibody.tree import JacobianWrtVariable

    wd, sim = _walker()
    ctx = sim.get_mutable_context()
    plant = wd.plant
    pc = plant.GetMyMutableContextFromRoot(ctx)
    wd.body.set_trunk_state(pc, [0.0, 3.0, 0.0], RotationMatrix(), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    m = plant.CalcTotalMass(pc)
    F = np.array([120.0, -80.0, 40.0])  # Drake world
    wd.push.set_pulse(wd.push.GetMyMutableContextFromRoot(ctx), 0.05, 0.2, F)
    W = plant.world_frame()
    h = 1e-3
    balance, applied = [], []
    for n in range(350):
        J = plant.CalcJacobianCenterOfMassTranslationalVelocity(pc, JacobianWrtVariable.kV, W, W)
        bias = plant.CalcBiasCenterOfMassTranslationalAcceleration(pc, JacobianWrtVariable.kV, W, W)
        v0 = plant.GetVelocities(pc).copy()
        applied.append(wd.push.force_at(wd.push.GetMyContextFromRoot(ctx), ctx.get_time()))
        sim.AdvanceTo((n + 1) * h)
        balance.append(m * (J @ (plant.GetVelocities(pc) - v0) / h + bias) - m * np.array([0.0, 0.0, -G]))
    balance, applied = np.array(balance), np.array(applied)
    feet_z = [plant.CalcPointsPositions(pc, wd.body.foot_frames[leg], np.zeros((3, 1)), W)[2, 0] for leg in ("left", "right")]
    assert min(feet_z) > 0.5  # really in the air
    assert np.count_nonzero(applied[:, 0]) == 200
    np.testing.assert_allclose(balance, applied, atol=1e-6 * m * G)
    np.testing.assert_allclose(balance.sum(axis=0) * h, F * 0.2, atol=1e-4)  # the impulse F Δt [N s]


def test_pulse_force_acts_at_trunk_com_for_the_pulse_steps_only():
    wd, sim = _walker()
    ctx = sim.get_mutable_context()
    pctx = wd.push.GetMyMutableContextFromRoot(ctx)
    wd.push.set_pulse(pctx, 0.1, 0.2, [0.0, 50.0, 0.0])
    on = [t for t in np.arange(0.0, 0.5, 1e-3) if np.any(wd.push.force_at(pctx, t) != 0)]
    assert len(on) == 200 and on[0] == pytest.approx(0.1) and on[-1] == pytest.approx(0.299)
    F = wd.push.GetOutputPort("spatial_force").Eval(pctx)
    assert len(F) == 1 and F[0].body_index == wd.body.trunk.index()
    np.testing.assert_array_equal(F[0].p_BoBq_B, np.zeros(3))  # the trunk frame origin = the trunk COM
    # the trunk's mass sits at its frame origin: the COM of trunk + welded inertia body
    inertia = wd.plant.GetBodyByName("trunk_inertia").default_spatial_inertia()
    np.testing.assert_allclose(inertia.get_com(), np.zeros(3), atol=1e-12)


@pytest.mark.parametrize("controller", ["fused", "block_diagram"])
def test_trial_from_restored_context_equals_trial_from_scratch(controller):
    """The study re-uses one walked-up context for every push: that must give what a fresh walk
    with the same pulse gives, and a trial in between must leave nothing behind."""
    T0, T1 = 0.3, 0.6

    def state(wd, sim):
        return wd.plant.GetPositionsAndVelocities(wd.plant.GetMyContextFromRoot(sim.get_context())).copy()

    wd, sim = _walker(controller)
    ctx = sim.get_mutable_context()
    sim.AdvanceTo(T0)
    saved = ctx.Clone()
    runs = []
    for F in ([0.0, 300.0, 0.0], [-200.0, 0.0, 0.0], [0.0, 300.0, 0.0]):
        ctx.SetTimeStateAndParametersFrom(saved)
        wd.push.set_pulse(wd.push.GetMyMutableContextFromRoot(ctx), T0, 0.2, F)
        sim.Initialize()
        sim.AdvanceTo(T1)
        runs.append(state(wd, sim))
    wd2, sim2 = _walker(controller)
    wd2.push.set_pulse(wd2.push.GetMyMutableContextFromRoot(sim2.get_mutable_context()), T0, 0.2, [0.0, 300.0, 0.0])
    sim2.AdvanceTo(T1)
    scratch = state(wd2, sim2)
    np.testing.assert_allclose(runs[0], scratch, rtol=0, atol=1e-9)
    np.testing.assert_allclose(runs[2], scratch, rtol=0, atol=1e-9)
    assert np.abs(runs[1] - runs[0]).max() > 1e-3  # the pushes differ


# ------------------------------------------------------------------ protocol logic
def _fake(threshold, record):
    def survives(f):
        record.append(f)
        return f <= threshold
    return survives


def test_protocol_steps_50_then_5_from_the_last_force_survived():
    seen = []
    thr, fail, trials = threshold_search(_fake(137.0, seen))
    assert seen == [50, 100, 150, 105, 110, 115, 120, 125, 130, 135, 140]
    assert (thr, fail) == (135.0, 140.0)
    assert [s for _, s, _ in trials] == ["coarse"] * 3 + ["fine"] * 8


def test_protocol_does_not_rerun_the_coarse_failure():
    seen = []
    thr, fail, _ = threshold_search(_fake(149.0, seen))
    assert seen == [50, 100, 150, 105, 110, 115, 120, 125, 130, 135, 140, 145]  # 150 N is known to fall
    assert (thr, fail) == (145.0, 150.0)


def test_protocol_first_force_falls_and_maximum():
    seen = []
    assert threshold_search(_fake(12.0, seen))[:2] == (10.0, 15.0)
    assert seen == [50, 5, 10, 15]
    assert threshold_search(_fake(1e9, []), maximum=200.0)[:2] == (200.0, None)
    assert threshold_search(lambda f: False)[:2] == (0.0, 5.0)


def test_protocol_takes_the_first_fall_when_survival_is_not_monotone():
    # survives 50, falls at 100, survives 55..65, falls 70 (though 75 would survive): threshold 65
    ok = {50, 55, 60, 65, 75, 80}
    assert threshold_search(lambda f: f in ok)[:2] == (65.0, 70.0)


def test_min_and_median_over_onsets():
    assert over_onsets([85.0, 120.0, 95.0, 150.0]) == {"min": 85.0, "median": 107.5, "n": 4}
    assert over_onsets([None, 40.0]) == {"min": 40.0, "median": 40.0, "n": 1}
    assert over_onsets([]) == {"min": None, "median": None, "n": 0}


def test_steps_to_recover_counts_steps_until_the_gait_stays_in_band():
    scn = PushScenario()
    ref = [{"length_m": 0.6 + 0.01 * s, "width_m": 0.1, "speed_m_s": 1.25} for s in (-1, 1, -1, 1, 0)]
    band = recovery_band(ref, scn)
    assert band["width_m"] == (pytest.approx(0.1), scn.recovery_width_m)  # no spread: the floor
    ok = {"length_m": 0.6, "width_m": 0.1, "speed_m_s": 1.25}
    wide = dict(ok, width_m=0.25)
    assert steps_to_recover([wide, wide, ok, ok, ok], band, 2) == 2
    assert steps_to_recover([ok] * 5, band, 2) == 0
    assert steps_to_recover([ok, wide, ok, ok], band, 2) == 2  # out again at step 2: counted from step 3
    assert steps_to_recover([wide, wide, wide, ok], band, 2) is None  # one in-band step is not enough


def test_step_measures_of_straight_walking():
    # trunk at 0.6 m per step along model x; feet alternate at z = ±0.05 (z right), 0.5 s per step
    recs = []
    for k in range(6):
        leg = "left" if k % 2 == 0 else "right"
        x = 0.6 * k
        aL = np.array([x if leg == "left" else x - 0.6, -0.05])
        aR = np.array([x if leg == "right" else x - 0.6, 0.05])
        recs.append((0.5 * k, leg, np.array([x - 0.3, 0.0]), aL, aR))
    m = step_measures(recs)
    assert len(m) == 4
    for s in m:
        assert s["length_m"] == pytest.approx(0.6) and s["width_m"] == pytest.approx(0.1) and s["speed_m_s"] == pytest.approx(1.2)


# ------------------------------------------------------------------ conventions and scenario
def test_direction_convention():
    h = [1.0, 0.0]  # walking along Drake +x; Drake +y is the walker's left
    np.testing.assert_allclose(push_direction("forward", h, "left"), [1, 0, 0])
    np.testing.assert_allclose(push_direction("backward", h, "right"), [-1, 0, 0])
    np.testing.assert_allclose(push_direction("lateral", h, "left"), [0, 1, 0])  # toward the stance (left) side
    np.testing.assert_allclose(push_direction("medial", h, "left"), [0, -1, 0])
    np.testing.assert_allclose(push_direction("lateral", h, "right"), [0, -1, 0])
    np.testing.assert_allclose(push_direction("lateral", [0.0, 2.0], "left"), [-1, 0, 0], atol=1e-15)  # heading +y: left is -x
    with pytest.raises(ValueError, match="direction"):
        push_direction("up", h, "left")


@pytest.mark.parametrize("override, message", [
    ("directions=[up]", "directions\\[0\\] = 'up' is not allowed"),
    ("directions=[]", "directions: give at least one"),
    ("directions=[medial, medial]", "at most once"),
    ("fine_step_N=60", "fine_step_N = 60.0 must not exceed coarse_step_N"),
    ("pulse_s=3", "pulse_s = 3.0 is out of range: allowed \\[0.001, 2.0\\]"),
    ("onsets=0", "onsets = 0 is out of range"),
    ("first_leg=middle", "first_leg = 'middle' is not allowed"),
    ("walk.contact_solver=euler", "walk.contact_solver = 'euler' is not allowed"),
    ("forces_N=[-5]", "forces_N\\[0\\] = -5 is out of range"),
])
def test_scenario_errors_name_the_field(override, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(PushScenario, None, [override])


def test_cli_rejects_a_bad_scenario_naming_the_field(capsys):
    from walker.cli import main

    assert main(["push", "--onsets", "0"]) == 2
    assert "onsets = 0 is out of range: allowed [1, 40]" in capsys.readouterr().err
    assert main(["robustness", "--set", "perturbations=-1"]) == 2
    assert "perturbations = -1 is out of range" in capsys.readouterr().err
