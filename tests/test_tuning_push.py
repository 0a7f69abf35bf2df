"""Robustness in the tuner (issue 10 item 3): the push and solver options of the walking cost."""
import dataclasses

import numpy as np
import pytest

from walker.model.scenario import ScenarioError, load_scenario
from walker.studies.walking import WalkResult, WalkScenario
from walker.tuning import objectives as O
from walker.tuning.objectives import (C0, MARKERS, EvalResult, Objective, WalkingCost, WalkingObjective, push_draws,
                                      push_force_of_angle, push_term)

from .tuning_objectives import QuadraticScenario


def _cost(*overrides):
    return load_scenario(WalkingCost, None, list(overrides))


def _steady(n=6):
    """A perfectly periodic walk: d_steady = 0, cost c0."""
    m = np.array([np.zeros((len(MARKERS), 3)) + [1.3 * k, 0.0, 0.0] for k in range(n)])
    return WalkResult(fell=False, distance_m=1.3 * (n - 1), markers_at_left_heel_strikes=m, duration_s=8.0)


def test_the_tuner_body_and_push_study_share_one_definition_of_the_push_names():
    """walker.model.names defines them once (the tuner used to carry its own copies)."""
    from walker.body.perturbation import DIRECTION_ANGLE_DEG, DIRECTIONS
    from walker.body.plant import CONTACT_SOLVERS
    from walker.studies.push import PAPER_N

    assert O.PAPER_PUSH_N is PAPER_N and O.DIRECTION_ANGLE_DEG is DIRECTION_ANGLE_DEG
    assert O.PUSH_DIRECTIONS is DIRECTIONS and O.CONTACT_SOLVERS is CONTACT_SOLVERS


def test_push_direction_angle_gives_the_named_directions():
    from walker.body.perturbation import DIRECTION_ANGLE_DEG, push_direction, push_direction_angle

    h = [0.6, 0.8]
    for leg in ("left", "right"):
        for name, a in DIRECTION_ANGLE_DEG.items():
            np.testing.assert_allclose(push_direction_angle(a, h, leg), push_direction(name, h, leg), atol=1e-12)
        u = push_direction_angle(45.0, h, leg)
        assert np.linalg.norm(u) == pytest.approx(1.0) and u[2] == 0.0
        np.testing.assert_allclose(u, (push_direction("forward", h, leg) + push_direction("lateral", h, leg)) / np.sqrt(2))


def test_force_of_angle_is_the_paper_force_on_the_axes_and_an_ellipse_between():
    assert [push_force_of_angle(a) for a in (0, 90, 180, 270, 360)] == pytest.approx([165, 340, 130, 305, 165])
    # 45 deg between forward (165) and lateral (340): 1 / sqrt(0.5 / 165^2 + 0.5 / 340^2)
    assert push_force_of_angle(45.0) == pytest.approx(1.0 / np.sqrt(0.5 / 165 ** 2 + 0.5 / 340 ** 2))
    assert push_force_of_angle(225.0) == pytest.approx(1.0 / np.sqrt(0.5 / 130 ** 2 + 0.5 / 305 ** 2))


def test_push_draws_common_within_a_generation_new_between_and_inside_the_bands():
    c = _cost("push_trials=8", "push_force_fraction=[0.25, 0.75]", "push_onsets=3", "push_delay_max_s=0.4", "push_seed=5")
    g1, g1b, g2 = push_draws(c, 1), push_draws(c, 1), push_draws(c, 2)
    assert g1 == g1b and g1 != g2 and push_draws(dataclasses.replace(c, push_seed=6), 1) != g1
    for d in g1 + g2:
        f = O.PAPER_PUSH_N[d["direction"]]
        assert 0.25 * f <= d["force_N"] <= 0.75 * f
        assert 0.0 <= d["delay_s"] <= 0.4 and d["onset"] in (0, 1, 2)
        assert d["angle_deg"] == O.DIRECTION_ANGLE_DEG[d["direction"]]
    # stratified: 8 trials = every direction twice, in an order shuffled per generation
    for g in (g1, g2):
        assert sorted(d["direction"] for d in g) == sorted(2 * list(O.PUSH_DIRECTIONS))
        assert [d["direction"] for d in g[:4]] == [d["direction"] for d in g[4:]]
    assert len({tuple(d["direction"] for d in push_draws(c, g)[:4]) for g in range(1, 20)}) > 3
    # angle draws: a force band in N applies to every angle; without it the ellipse of the paper's forces
    a = push_draws(_cost("push_trials=50", "push_directions=[angle]", "push_force_N=[100, 120]"), 3)
    assert all(d["direction"] is None and 100 <= d["force_N"] <= 120 and 0 <= d["angle_deg"] < 360 for d in a)
    assert np.ptp([d["angle_deg"] for d in a]) > 300
    a = push_draws(_cost("push_trials=20", "push_directions=[angle]", "push_force_fraction=[1, 1]"), 3)
    assert all(d["force_N"] == pytest.approx(push_force_of_angle(d["angle_deg"])) for d in a)


def test_push_term_by_hand():
    c = _cost("push_trials=4", "push_weight=100", "push_shortfall_weight=0.5", "push_pulse_s=0.2", "push_survive_s=1.8")
    T = 2.0
    trials = [{"survived": True, "up_s": T}, {"survived": False, "up_s": 0.5},
              {"survived": False, "up_s": 1.5}, {"survived": True, "up_s": T}]
    term, info = push_term(c, trials)
    short = (0 + (1 - 0.5 / T) + (1 - 1.5 / T) + 0) / 4  # = 0.25
    assert info["push_fell_fraction"] == 0.5 and info["push_shortfall"] == pytest.approx(short)
    assert term == pytest.approx(100 * (0.5 + 0.5 * 0.25))
    assert push_term(c, [{"survived": True, "up_s": T}] * 3)[0] == 0.0
    assert push_term(c, [{"survived": False, "up_s": 0.0}] * 3)[0] == pytest.approx(100 * (1 + 0.5))


@pytest.mark.parametrize("override, message", [
    ("push_force_fraction=[0.8, 0.2]", "push_force_fraction = \\[0.8, 0.2\\]: give \\[lo, hi\\]"),
    ("push_force_N=[100]", "push_force_N = \\[100.0\\]: give \\[lo, hi\\]"),
    ("push_directions=[up]", "push_directions\\[0\\] = 'up' is not allowed"),
    ("contact_solvers=[euler]", "contact_solvers\\[0\\] = 'euler' is not allowed"),
    ("push_trials=101", "push_trials = 101 is out of range: allowed \\[0, 100\\]"),
    ("push_weight=600", "push_weight \\* \\(1 \\+ push_shortfall_weight\\) must stay below c0"),
])
def test_cost_option_errors_name_the_field(override, message):
    with pytest.raises(ScenarioError, match=message):
        _cost("push_trials=4", override)


def test_evaluate_adds_the_push_term_skips_pushes_after_a_fall_and_averages_solvers(monkeypatch):
    """Stubbed simulation: the walk is periodic (base cost c0), the first trial of each walk falls
    0.5 s into its 2-s window; with a fall of the walk no push runs."""
    calls = []

    def fake_push_trials(scn, config, draws):
        calls.append((scn.contact_solver, scn.initial_speed_m_s, [d["force_N"] for d in draws]))
        if scn.initial_speed_m_s < 1.0:  # this start falls before the pushes
            fell = dataclasses.replace(_steady(), fell=True, fall_time_s=3.0, distance_m=4.0)
            return fell, []
        out = [{**d, "survived": i > 0, "up_s": 0.5 if i == 0 else 2.0} for i, d in enumerate(draws)]
        return _steady(), out

    monkeypatch.setattr(O, "run_push_trials", fake_push_trials)
    c = _cost("push_trials=4", "push_weight=80", "push_pulse_s=0.2", "push_survive_s=1.8",
              "contact_solvers=[sap, similar]", "start_speeds_m_s=[1.3, 0.5]")
    r = WalkingObjective(c).evaluate(WalkScenario(), generation=7)
    term = 80 * (1 / 4 + (1 - 0.5 / 2.0) / 4)
    assert [(m, v) for m, v, _ in calls] == [("sap", 1.3), ("similar", 1.3), ("sap", 0.5), ("similar", 0.5)]
    assert all(f == [d["force_N"] for d in push_draws(c, 7)] for _, _, f in calls)  # the same pushes everywhere
    assert r.cost == pytest.approx(((C0 + term) * 2 + (2 * C0 - 4.0) * 2) / 4) and r.fell and r.fall_time == 3.0
    s = r.info["starts"]
    assert [(x["contact_solver"], x["initial_speed_m_s"]) for x in s] == [("sap", 1.3), ("similar", 1.3), ("sap", 0.5),
                                                                           ("similar", 0.5)]
    assert s[0]["push_term"] == pytest.approx(term) and len(s[0]["push_trials"]) == 4 and "push_skipped" in s[2]
    # the draws follow the generation the worker is told
    WalkingObjective(c).evaluate_at(WalkScenario(), 8)
    assert calls[-1][2] == [d["force_N"] for d in push_draws(c, 8)] != calls[0][2]


class _GenerationObjective(Objective):
    """Cost = the generation the evaluation was told (checks the plumbing run → backend → objective)."""

    name = "generation-test"
    groups = {}
    default_params = ("x",)

    @property
    def schema(self):
        return QuadraticScenario

    def evaluate(self, scenario):
        return EvalResult(-1.0)

    def evaluate_at(self, scenario, generation):
        return EvalResult(float(generation), info={"generation": generation})


def test_the_run_tells_every_evaluation_its_generation(tmp_path):
    from walker.tuning.run import read_evaluations, tune

    tune(tmp_path / "g", _GenerationObjective(), params=["x"], generations=3, popsize=4, workers=0)
    recs = read_evaluations(tmp_path / "g")
    assert len(recs) == 12 and all(r["info"]["generation"] == r["generation"] == r["cost"] for r in recs)


def test_a_real_push_cost_tiny_push_survives_huge_push_falls():
    """The default set, 3 s walked, then two pushes from clones of its context: 20 N lateral
    survives; 3000 N (a 600 N·s impulse, 8 m/s on 75 kg) falls within the pulse window."""
    from walker.studies.walking import load_params_file

    scn = load_scenario(WalkScenario, None, list(load_params_file("drake").items()) + [("duration_s", 3.0)])
    c = _cost("push_trials=2", "push_survive_s=1.5")
    draws = [{"onset": 0, "delay_s": 0.1, "direction": "lateral", "angle_deg": 90.0, "force_N": 20.0},
             {"onset": 1, "delay_s": 0.2, "direction": None, "angle_deg": 45.0, "force_N": 3000.0}]
    walk, trials = O.run_push_trials(scn, c, draws)
    assert not walk.fell and walk.duration_s == pytest.approx(3.0) and len(walk.markers_at_left_heel_strikes) >= 2
    assert trials[0]["survived"] and trials[0]["up_s"] == pytest.approx(1.7) and trials[0]["onset_leg"] == "left"
    assert not trials[1]["survived"] and 0.0 < trials[1]["up_s"] < 1.0 and trials[1]["onset_leg"] == "right"
    term, info = push_term(c, trials)
    assert info["push_fell_fraction"] == 0.5 and 0.5 * c.push_weight < term < c.push_weight


def test_screen_robustness_stage_runs_walker_robustness_on_the_best_candidates(tmp_path, capsys):
    """The best candidate (lowest cost below the bound) on the run's base set, its tuned value on top,
    through walker robustness (shortened to 1-s checks, one solver, no pushes)."""
    import json

    import yaml

    from walker.model.scenario import dump_scenario
    from walker.tuning import screen

    run = tmp_path / "run-b"
    run.mkdir()
    base = WalkScenario(step_duration_s=0.55, duration_s=9.0, contact_solver="similar")
    (run / "run.json").write_text(json.dumps({"base_scenario": dump_scenario(base)}))
    recs = [{"generation": 1, "index": 0, "cost": 1050.0, "params": {"params.theta0": -0.14}},
            {"generation": 1, "index": 1, "cost": 1010.0, "params": {"params.theta0": -0.12}},
            {"generation": 1, "index": 2, "cost": 1900.0, "params": {"params.theta0": -0.10}}]
    (run / "evaluations.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert screen.base_overrides(run)["step_duration_s"] == 0.55 and "duration_s" not in screen.base_overrides(run)
    out = tmp_path / "screen"
    argv = ["--runs", str(run), "--robustness", str(out), "--top", "1", "--workers", "1", "--set", "long_walk_s=1",
            "check_s=1", "initial_speeds_m_s=[1.2]", "solvers=[sap]", "perturbations=0", "push_checks=false"]
    assert screen.main(argv) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 1 and (lines[0]["gen"], lines[0]["idx"], lines[0]["cost"]) == (1, 1, 1010.0)
    scn = yaml.safe_load((out / "run-b-g1-c1" / "scenario.yaml").read_text())
    assert scn["walk"]["params"]["theta0"] == -0.12 and scn["walk"]["step_duration_s"] == 0.55
    assert scn["walk"]["contact_solver"] == "sap"  # the base's numerics are not the candidate's parameter set
    s = json.loads((out / "run-b-g1-c1" / "summary.json").read_text())
    assert lines[0]["all_passed"] == s["all_passed"] and lines[0]["failed"] == [c["name"] for c in s["checks"] if not c["passed"]]
    assert {c["name"] for c in s["checks"]} >= {"long_walk_1s", "initial_speed_1.2", "contact_solver_sap"}
    assert all(c["passed"] for c in s["checks"] if c["name"] != "parameter_perturbations")
