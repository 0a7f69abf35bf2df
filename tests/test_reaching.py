"""Fixed-trunk swing-leg movements (paper "Swing leg movement"): kinematics, metrics, diagram, short reaches."""
import json
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import Diagram, DiagramBuilder

from walker.body.plant import add_body
from walker.diagrams import LAYERS, build_fixed_trunk, write_diagrams
from walker.body.kinematics import ankle_position, ankle_positions, leg_ik
from walker.model.params import N_JOINTS, initial_joint_angles
from walker.model.scenario import ScenarioError, load_scenario
from walker.studies import analysis
from walker.studies import reaching as R

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fixed_body():
    b = DiagramBuilder()
    body = add_body(b, fixed_trunk=True, trunk_position_model=(0.0, 0.0, 0.0))
    return body, body.plant.CreateDefaultContext()


@pytest.mark.parametrize("side", ["left", "right"])
def test_closed_form_kinematics_match_drake_and_invert_exactly(fixed_body, side):
    body, ctx = fixed_body
    rng = np.random.default_rng(3)
    for _ in range(20):
        q8 = initial_joint_angles()
        q4 = np.array([rng.uniform(1.2, 3.8), rng.uniform(-0.2, 0.8), rng.uniform(0.6, 3.05), rng.uniform(1.3, 2.2)])
        sl = slice(0, 4) if side == "left" else slice(4, 8)
        q8[sl] = q4
        body.set_joint_state(ctx, q8, np.zeros(8))
        p_drake = body.ankle_positions(ctx)[0 if side == "left" else 1]
        np.testing.assert_allclose(ankle_position(q4, side), p_drake, atol=1e-12)
        np.testing.assert_allclose(ankle_positions(q4[None], side)[0], p_drake, atol=1e-12)
        np.testing.assert_allclose(leg_ik(p_drake, side), q4[:3], atol=1e-9)
    with pytest.raises(ValueError, match="out of reach"):
        leg_ik(np.array([0.0, -2.0, -0.1]), side)


def test_centre_out_targets_span_the_papers_path_lengths():
    scn = R.ReachScenario()
    mv = R.center_out_movements(scn)
    t = np.arange(0, mv.end_time, 1e-3)
    p = ankle_positions(R.planned_trajectory(mv, t, "left"), "left")
    lengths = [analysis.path_length(p[m]) for m in R.movement_windows(mv, t)]
    assert len(lengths) == 24
    # paper: "path lengths between roughly 0.20–0.55 m"
    assert 0.15 < min(lengths) < 0.25 and 0.5 < max(lengths) < 0.6
    # every target is reached by IK exactly (round trip through the closed-form FK)
    for tgt, p_t in zip(mv.targets[::2], scn.center_out.targets_m):
        np.testing.assert_allclose(ankle_positions(tgt[None], "left")[0], p_t, atol=1e-12)


def test_nrmse_definition_reproduces_the_papers_numbers_from_the_authors_own_outputs():
    """The nRMSE of walker.studies.analysis, applied to the authors' fixed-trunk runs, gives the paper's values."""
    co = R.authors_metrics("center-out")
    assert co["ankle_path_nrmse"] == pytest.approx(R.PAPER["center-out"]["ankle_path_nrmse"], rel=0.1)
    sin = R.authors_metrics("sinusoid")["nrmse"]
    for j, paper in R.PAPER["sinusoid"]["nrmse"].items():
        assert sin[j] == pytest.approx(paper, rel=0.25), (j, sin[j], paper)


def test_random_targets_respect_range_and_slack_length():
    scn = load_scenario(R.ReachScenario, None, ["random.range_source=soft_limits"])
    tg = R.random_targets(scn, 200, np.random.default_rng(0))
    from walker.model.params import joint_limits

    jl = joint_limits()
    lo = jl.q_min[:4] + 0.15 * jl.range_of_motion[:4]
    hi = jl.q_min[:4] + 0.85 * jl.range_of_motion[:4]
    assert np.all(tg >= lo) and np.all(tg <= hi)
    assert all(R.feasible(q, "left") for q in tg)
    # some uniform draws are infeasible: the filter is doing something
    raw = np.random.default_rng(1).uniform(lo, hi, size=(500, 4))
    assert not all(R.feasible(q, "left") for q in raw)
    # default: the intervals of the authors' own random runs
    lo, hi = R.random_target_bounds(R.ReachScenario())
    tg = R.random_targets(R.ReachScenario(), 100, np.random.default_rng(0))
    assert np.all(tg >= lo) and np.all(tg <= hi) and np.all(hi - lo > 0.19)


def test_fixed_trunk_diagram_is_wired_without_loops_and_names_its_blocks():
    q0 = initial_joint_angles()
    fd = build_fixed_trunk(R.MovementSchedule([0.0], [0.5], [q0], np.ones(N_JOINTS)))
    # one sub-diagram per layer at the top, the blocks inside them
    layers = {s.get_name(): s for s in fd.diagram.GetSystems() if isinstance(s, Diagram)}
    assert set(layers) == set(LAYERS) and fd.layers.keys() == layers.keys()
    inside = {name: {s.get_name() for s in d.GetSystems()} for name, d in layers.items()}
    for layer, blocks in {"body": ("plant", "joint_limits"), "muscles": ("muscles", "musculoskeletal_geometry"),
                          "sensors": ("state_estimate", "trunk_state"), "spinal": ("stretch_reflex",),
                          "supraspinal": ("schedule", "planner", "inverse_dynamics", "force_distribution",
                                          "inverse_muscle_model")}.items():
        assert set(blocks) <= inside[layer], (layer, inside[layer])
    ctx = fd.diagram.CreateDefaultContext()
    fd.initialize(ctx, q0)
    # with the muscles just slack and no planned acceleration, the only torque demand is gravity
    tau = layers["supraspinal"].GetOutputPort("desired_torque").Eval(layers["supraspinal"].GetMyContextFromRoot(ctx))
    assert np.all(np.isfinite(tau)) and abs(tau[0]) > 1.0
    # the handles are the leaf blocks inside the layers: the same value through either
    leaf = fd.inverse_dynamics.GetOutputPort("joint_torque").Eval(fd.inverse_dynamics.GetMyContextFromRoot(ctx))
    assert np.array_equal(leaf, tau)


def test_committed_diagram_matches_the_generated_one(tmp_path):
    written = write_diagrams(tmp_path)
    names = lambda p: sorted(re.findall(r"name=([A-Za-z0-9_]+)", Path(p).read_text()))  # noqa: E731
    for name in ("fixed_trunk", "walking", "fixed_trunk_blocks", "walking_blocks"):
        assert names(tmp_path / f"{name}.dot") == names(ROOT / "diagrams" / f"{name}.dot"), "run `walker diagram`"
        assert (tmp_path / f"{name}.svg").read_text().lstrip().startswith(("<?xml", "<svg", "<!DOCTYPE"))
    # the top level shows the layers, the blocks drawing what is inside them
    assert set(LAYERS) <= set(names(tmp_path / "walking.dot"))
    assert "stance_reflexes_left" not in names(tmp_path / "walking.dot")
    assert "stance_reflexes_left" in names(tmp_path / "walking_blocks.dot")
    assert len(written) == 8


def _short_centre_out(n_movements, **kw):
    scn = R.ReachScenario(**kw)
    mv = R.center_out_movements(scn)
    return scn, R.Movements(mv.q_start, mv.targets[:n_movements], mv.durations[:n_movements])


def test_short_reach_follows_the_plan_and_returns_to_the_centre():
    """First out-and-back centre-out movement (1 s): measured 1.1 mm / 0.05 mm end error, nRMSE 0.042 / 0.025."""
    scn, mv = _short_centre_out(2)
    res = R.simulate(scn, mv)
    assert res["status"] == "completed"
    m = R.center_out_metrics(mv, res["t"], res["joint_state"][:, :4], "left")
    assert m["end_deviation_max_m"] < 2.5e-3
    assert max(m["ankle_path_nrmse_per_movement"]) < 0.06
    # the target is 0.44 m from the centre: the leg really went there
    assert m["path_length_m"]["max"] > 0.4


def test_without_the_voluntary_command_the_leg_does_not_reach():
    """Control: the planner disabled (no joint planned) leaves the ankle far from the target."""
    scn, mv = _short_centre_out(1)
    sched = R.make_schedule(mv, "left", hold_other_leg=False)
    sched.mask[:] = 0.0
    from pydrake.systems.analysis import Simulator

    fd = build_fixed_trunk(R.MovementSchedule(sched.starts, sched.durations, sched.targets, np.zeros(N_JOINTS)))
    sim = Simulator(fd.diagram)
    fd.initialize(sim.get_mutable_context(), mv.q_start)
    sim.AdvanceTo(0.5)
    q = fd.plant.GetPositions(fd.plant.GetMyContextFromRoot(sim.get_context()))[fd.body.q_joint_index]
    err = np.linalg.norm(ankle_positions(q[None, :4])[0] - ankle_positions(mv.targets[:1])[0])
    assert err > 0.2


def test_diverging_run_stops_cleanly_and_reports_why():
    scn, mv = _short_centre_out(1)
    bad = R.Movements(mv.q_start, np.full((1, 4), np.nan), mv.durations[:1])
    res = R.simulate(scn, bad, chunk=0.05)
    # NaN targets: the leg is thrown out of its range (caught at that step) before the state turns NaN
    assert res["status"] == "diverged" and ("non-finite" in res["reason"] or "outside its range" in res["reason"])
    assert len(res["t"]) > 0 and res["sim_s"] < 0.5


def test_scenario_errors_name_the_key_and_the_allowed_range():
    with pytest.raises(ScenarioError, match=r"period_s = 0.5 is out of range: allowed \[0.0001, 0.002\]"):
        load_scenario(R.ReachScenario, None, ["period_s=0.5"])
    with pytest.raises(ScenarioError, match="unknown key center_out.targetz"):
        load_scenario(R.ReachScenario, None, ["center_out.targetz=1"])
    with pytest.raises(ScenarioError, match="study = 'walk' is not allowed"):
        load_scenario(R.ReachScenario, "study: walk\n")
    with pytest.raises(ScenarioError, match="workers: expected an integer"):
        load_scenario(R.ReachScenario, None, ["workers=two"])
    with pytest.raises(ValueError, match=r"random.movement_times_s\[1\] = 9.0 is out of range"):
        load_scenario(R.ReachScenario, None, ["random.movement_times_s=[0.5, 9.0]"])
    s = load_scenario(R.ReachScenario, "study: sinusoid\nsinusoid: {frequency_hz: 2}\n", ["random.seed=4"])
    assert s.study == "sinusoid" and s.sinusoid.frequency_hz == 2.0 and s.random.seed == 4


def test_cli_writes_every_output_of_a_short_study(tmp_path):
    from walker.cli import main

    rc = main(["reach", "sinusoid", "--out", str(tmp_path), "--set", "sinusoid.duration_s=1.0"])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["study"] == "sinusoid" and set(s["metrics"]["nrmse"]) == {"hip_pitch", "hip_roll", "knee", "ankle"}
    assert s["paper"]["nrmse"]["ankle"] == 0.09
    for f in ("timeseries.npz", "timeseries.csv", "joint_trajectories.png", "muscles.png", "replay.html", "scenario.yaml"):
        assert (tmp_path / f).stat().st_size > 0, f
    # the resolved scenario reproduces the run's settings
    again = load_scenario(R.ReachScenario, tmp_path / "scenario.yaml")
    assert again.sinusoid.duration_s == 1.0
    assert main(["reach", "sinusoid", "--out", str(tmp_path / "x"), "--set", "leg=middle"]) == 2


def test_replay_html_contains_the_body_geometry(tmp_path):
    """The Meshcat replay carries the walker's visual geometry (25 illustration shapes), not an empty scene."""
    from walker.studies.animation import write_replay

    t = np.linspace(0.0, 0.2, 21)
    q = np.tile(initial_joint_angles(), (len(t), 1))
    q[:, 2] -= np.linspace(0, 0.5, len(t))
    html = write_replay(tmp_path / "r.html", t, q, fixed_trunk=True).read_text()
    assert html.count("set_object") >= 10
