"""walker robustness: the check list, the perturbations, pass rules and resuming (fake simulations)."""
import json

import numpy as np
import pytest

from walker.studies import robustness as R
from walker.model.scenario import ScenarioError, load_scenario


def test_the_checks_of_the_issue():
    scn = load_scenario(R.RobustnessScenario, None, ["solvers=[sap, similar]"])
    names = [n for n, _, _ in R.walk_jobs(scn)]
    assert names[:9] == ["long_walk_1000s", "initial_speed_1", "initial_speed_1.15", "initial_speed_1.45", "initial_speed_1.6",
                         "contact_solver_sap", "contact_solver_similar", "period_0.5ms", "muscle_substeps_2"]
    assert names[9:] == [f"perturbation_{i:02d}" for i in range(1, 21)]
    jobs = dict((n, w) for n, w, _ in R.walk_jobs(scn))
    assert jobs["long_walk_1000s"].duration_s == 1000.0 and jobs["initial_speed_1.45"].duration_s == 60.0
    assert jobs["initial_speed_1.45"].initial_speed_m_s == 1.45 and jobs["period_0.5ms"].period_s == 5e-4
    assert jobs["muscle_substeps_2"].muscle_substeps == 2 and jobs["contact_solver_sap"].contact_solver == "sap"


def test_installed_solvers_are_known_ones():
    s = R.available_contact_solvers()
    assert {"sap", "similar", "lagged"} <= set(s) <= set(R.SOLVERS)


def test_perturbations_change_every_controller_parameter_within_the_band():
    import dataclasses

    base = R.WalkScenario()
    rng = np.random.default_rng(3)
    s, f = R.perturbed(base, rng, 0.01)
    names = [x.name for x in dataclasses.fields(base.params)]
    assert len(f) == len(names) + len(R.CONTROLLER_FIELDS)
    assert all(0.99 <= v <= 1.01 for v in f.values()) and len(set(f.values())) == len(f)
    for n in names:
        assert getattr(s.params, n) == pytest.approx(getattr(base.params, n) * f[f"params.{n}"])
    assert s.step_duration_s == pytest.approx(base.step_duration_s * f["step_duration_s"])
    # the same seed draws the same perturbations (a resumed run checks the same sets)
    a = [w.params.theta0 for n, w, _ in R.walk_jobs(load_scenario(R.RobustnessScenario)) if n.startswith("perturbation")]
    b = [w.params.theta0 for n, w, _ in R.walk_jobs(load_scenario(R.RobustnessScenario)) if n.startswith("perturbation")]
    assert a == b and len(set(a)) == 20


def _fake_walk(fall_names):
    def run(name, walk, extra):
        fell = name in fall_names
        return {"name": name, "passed": not fell, "fell": fell, "fall_time_s": 12.0 if fell else None, "wall_s": 0.0}
    return run


def _fake_push(thresholds):
    def run(scn_yaml, k, direction):
        return {"onset": k + 1, "onset_leg": "left" if k % 2 == 0 else "right", "onset_time_s": 8.0 + k, "direction": direction,
                "max_force_survived_N": thresholds[direction][k], "first_failed_N": thresholds[direction][k] + 5,
                "steps_to_recover_at_max": 2, "trials": [{"force_N": 50.0}], "trace_survived": None, "trace_failed": None}
    return run


QUICKISH = ["perturbations=20", "solvers=[sap]", "push.onsets=2", "push.directions=[lateral, forward]"]


def test_pass_rules_and_resume(tmp_path, monkeypatch):
    scn = load_scenario(R.RobustnessScenario, None, QUICKISH)
    calls = []
    fall = {"perturbation_03", "perturbation_07"}  # 18 of 20 walk: exactly the 0.9 threshold
    monkeypatch.setattr(R, "run_walk_check", lambda *a: (calls.append(a[0]), _fake_walk(fall)(*a))[1])
    thr = {"lateral": [350.0, 345.0], "forward": [170.0, 120.0]}
    monkeypatch.setattr(R, "run_push_job", _fake_push(thr))
    plotted = []
    monkeypatch.setattr(R, "plot_push", lambda path, *a: plotted.append(path.name))  # figures: tested by walker push
    s = R.run_robustness(scn, tmp_path, workers=1)
    c = {x["name"]: x for x in s["checks"]}
    assert c["parameter_perturbations"]["fraction_walked"] == pytest.approx(0.9) and c["parameter_perturbations"]["passed"]
    assert c["push_lateral"]["passed"] and c["push_lateral"]["min_force_survived_N"] == 345.0
    assert not c["push_forward"]["passed"] and c["push_forward"]["median_force_survived_N"] == 145.0  # min 120 < 165
    assert s["complete"] and not s["all_passed"]
    assert plotted == ["push_lateral.png", "push_forward.png"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["checks"] == json.loads(json.dumps(on_disk["checks"])) and len(on_disk["checks"]) == len(s["checks"])
    # a killed run: drop the last 5 lines of the check log; --resume runs exactly those again
    lines = (tmp_path / "checks.jsonl").read_text().splitlines()
    (tmp_path / "checks.jsonl").write_text("\n".join(lines[:-5]) + "\n" + lines[-5][:20])  # and a half-written line
    lost = [json.loads(x)["name"] for x in lines[-5:]]
    calls.clear()
    s2 = R.run_robustness(scn, tmp_path, workers=1, resume=True)
    assert calls == lost
    assert [x["name"] for x in s2["checks"]] == [x["name"] for x in s["checks"]]
    with pytest.raises(ScenarioError, match="--resume: the scenario differs"):
        R.run_robustness(load_scenario(R.RobustnessScenario, None, QUICKISH + ["check_s=30"]), tmp_path, workers=1, resume=True)


def test_an_unfinished_run_does_not_pass(tmp_path, monkeypatch):
    scn = load_scenario(R.RobustnessScenario, None, QUICKISH + ["perturbations=0", "push_checks=false"])
    names = [n for n, _, _ in R.walk_jobs(scn)]
    s = R._write_summary(scn, tmp_path, [_fake_walk(set())(n, None, {}) for n in names[:2]], [], names, R.push_scenario(scn), {},
                         final=False)
    assert not s["complete"] and not s["all_passed"] and s["pending"] == names[2:]


@pytest.mark.parametrize("override, message", [
    ("solvers=[euler]", "solvers\\[0\\] = 'euler' is not allowed"),
    ("perturbation_size=0.9", "perturbation_size = 0.9 is out of range"),
    ("log_period_s=0.0015", "log_period_s = 0.0015 must be a whole multiple"),
    ("push.pulse_s=0", "push.pulse_s = 0.0 is out of range"),
])
def test_scenario_errors_name_the_field(override, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(R.RobustnessScenario, None, [override])
