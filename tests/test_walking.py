"""Walking (paper Fig. 2): the diagram, gait-event analysis and a short walk."""
import json

import numpy as np
import pytest

from walker.model.params import PARAM_GROUPS, ControllerParams, params_vector
from walker.model.scenario import ScenarioError, load_scenario
from walker.studies import gait_analysis as G
from walker.studies import human_reference as H
from walker.studies import walking as W


def test_controller_params_default_to_the_authors_53_values():
    p = ControllerParams()
    v = params_vector(p)
    assert v.shape == (53,)
    assert v[40] == pytest.approx(-0.127747894780279)  # p41 theta0
    assert v[50] == pytest.approx(2.0394)  # p51 swk early
    assert sum(len(g) for g in PARAM_GROUPS.values()) == 53


def test_scenario_rejects_bad_periods_and_unknown_parameters(tmp_path):
    with pytest.raises(ScenarioError, match="log_period_s = 0.0015 must be a whole multiple of period_s = 0.001"):
        load_scenario(W.WalkScenario, None, ["log_period_s=0.0015"])
    with pytest.raises(ScenarioError, match=r"params.G_GLU = -1.0 is out of range"):
        load_scenario(W.WalkScenario, None, ["params.G_GLU=-1.0"])
    f = tmp_path / "p.yaml"
    f.write_text("G_GLUE: 0.1\n")
    with pytest.raises(ScenarioError, match="unknown parameter"):
        W.load_params_file(f)
    f.write_text("params: {theta0: -0.13}\nduration_s: 3\nstep_duration_s: 0.55\n")
    assert W.load_params_file(f) == {"params.theta0": -0.13, "step_duration_s": 0.55}
    f.write_text("theta0: -0.13\nstep_duration_s: 0.55\n")
    assert W.load_params_file(f) == {"params.theta0": -0.13, "step_duration_s": 0.55}
    assert W.load_params_file("authors") == {}


def test_heel_strikes_and_clinical_angles_on_scripted_signals():
    flag = np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 0, 1])
    np.testing.assert_array_equal(G.heel_strikes(flag), [2, 7, 10])
    # a touch-down bounce (off for one sample) is not a new strike when 2 samples of swing are required
    np.testing.assert_array_equal(G.heel_strikes(flag, min_off_samples=2), [2, 7])
    q = np.tile([np.pi - 0.5, 0.1, np.pi - 1.0, np.pi / 2 + 0.2] * 2, (3, 1))
    a = G.clinical_angles(q, "left")
    assert a["hip_flexion"][0] == pytest.approx(np.degrees(0.5))
    assert a["hip_adduction"][0] == pytest.approx(-np.degrees(0.1))  # hip roll is abduction-positive
    assert a["knee_flexion"][0] == pytest.approx(np.degrees(1.0))
    assert a["ankle_dorsiflexion"][0] == pytest.approx(-np.degrees(0.2))  # plantarflexed


def _csv_rows(name):
    """The shipped CSV read with the csv module (independently of the loader's numpy parsing)."""
    import csv

    from walker.model.params import DATA_DIR

    with open(DATA_DIR / name, newline="") as f:
        return list(csv.reader(f))


def test_fukuchi_loader_reads_the_shipped_csv():
    """Rows read independently from ``human_gait_fukuchi2018.csv`` (a copy of shared/reference/gait)."""
    rows = _csv_rows("human_gait_fukuchi2018.csv")
    head, rows = rows[0], rows[1:]
    assert len(rows) == 101
    ref = H.human_reference("fukuchi2018")
    assert H.human_reference().name == H.DEFAULT_REFERENCE == "fukuchi2018"
    assert ref.joints == H.CLINICAL
    for i in (0, 17, 66, 74, 100):
        r = dict(zip(head, map(float, rows[i])))
        assert ref.percent[i] == r["percent"] == i
        for k in H.CLINICAL:
            assert ref.mean[k][i] == pytest.approx(r[f"{k}_mean"], abs=1e-12)
            assert ref.sd[k][i] == pytest.approx(r[f"{k}_sd"], abs=1e-12)
    assert ref.mean["knee_flexion"][74] == pytest.approx(62.3, abs=0.05)  # README key value


def test_myoassist_loader_converts_the_geyer_radians():
    """MyoAssist rows (rad, Geyer: hip and knee pi = straight, ankle pi/2 = neutral) become clinical degrees;
    the 100-row cycle is closed at 100 % by its first row; no hip adduction, no SD."""
    rows = [list(map(float, r)) for r in _csv_rows("human_gait_myoassist.csv")]
    ref = H.human_reference("myoassist")
    assert ref.joints == ("hip_flexion", "knee_flexion", "ankle_dorsiflexion") and ref.sd == {}
    for i in (0, 30, 72, 99):
        assert ref.mean["hip_flexion"][i] == pytest.approx(180.0 - np.degrees(rows[i][1]), abs=1e-9)
        assert ref.mean["knee_flexion"][i] == pytest.approx(180.0 - np.degrees(rows[i][2]), abs=1e-9)
        assert ref.mean["ankle_dorsiflexion"][i] == pytest.approx(90.0 - np.degrees(rows[i][3]), abs=1e-9)
    assert ref.mean["knee_flexion"][100] == ref.mean["knee_flexion"][0]
    # shared/reference/gait/README: ~28° hip flexion at heel strike, peak swing knee flexion ~58° near 72 %
    assert ref.mean["hip_flexion"][0] == pytest.approx(28, abs=3)
    k = int(np.argmax(ref.mean["knee_flexion"]))
    assert 65 <= k <= 78 and ref.mean["knee_flexion"][k] == pytest.approx(58, abs=5)
    with pytest.raises(ValueError, match="human_reference = 'winter' is not a known human reference"):
        H.human_reference("winter")


def test_fukuchi_signs_are_clinical():
    """Flexion, adduction, dorsiflexion positive: the stance hip adducts in loading response and abducts in
    swing; the knee flexes in swing; the ankle plantarflexes at push-off and dorsiflexes in late stance."""
    h = H.human_reference("fukuchi2018").mean
    assert 10 <= int(np.argmax(h["hip_adduction"])) <= 25 and h["hip_adduction"].max() > 4.0
    assert 55 <= int(np.argmin(h["hip_adduction"])) <= 75 and h["hip_adduction"].min() < -5.0
    assert h["hip_flexion"][0] > 20.0 and h["hip_flexion"][50] < 0.0  # flexed at heel strike, extended at 50 %
    assert 60 <= int(np.argmin(h["ankle_dorsiflexion"])) <= 70 and h["ankle_dorsiflexion"].min() < -10.0
    assert 40 <= int(np.argmax(h["ankle_dorsiflexion"][:60])) <= 50


def test_model_hip_roll_maps_to_clinical_adduction():
    """A known pose on the Drake plant: a positive hip roll moves the left ankle away from the midline
    (abduction), so its clinical hip adduction is negative; the same for the right leg."""
    from pydrake.systems.framework import DiagramBuilder

    from walker.body.plant import add_body

    body = add_body(DiagramBuilder(), time_step=0.0, fixed_trunk=True)
    pc = body.plant.CreateDefaultContext()
    q = np.array([np.pi, 0.0, np.pi, np.pi / 2] * 2)
    body.set_joint_state(pc, q)
    hip, ankle0 = body.hip_positions(pc), body.ankle_positions(pc)
    q[[1, 5]] = 0.2
    body.set_joint_state(pc, q)
    ankle = body.ankle_positions(pc)
    # model axes: z right; the left leg's midline side is +z, the right leg's is -z
    assert ankle[0, 2] < ankle0[0, 2] < hip[0, 2] + 1e-9 and ankle[1, 2] > ankle0[1, 2] > hip[1, 2] - 1e-9
    for leg in ("left", "right"):
        assert G.clinical_angles(q[None], leg)["hip_adduction"][0] == pytest.approx(-np.degrees(0.2))


def test_joint_nrmse_against_the_human_reference_closed_forms():
    """nRMSE = RMSE(model mean − human mean) / range(human mean) over the 101 points: 0 for the human mean
    itself, |c| / range for a curve shifted by c, std / range for a flat curve at the human mean's mean."""
    ref = H.human_reference("fukuchi2018")
    assert H.joint_nrmse(ref.mean, ref) == {k: 0.0 for k in H.CLINICAL}
    rng = {k: ref.mean[k].max() - ref.mean[k].min() for k in H.CLINICAL}
    assert rng["hip_adduction"] == pytest.approx(13.2, abs=0.1) and rng["hip_flexion"] == pytest.approx(40.4, abs=0.1)
    shifted = H.joint_nrmse({k: ref.mean[k] + 3.0 for k in H.CLINICAL}, ref)
    for k in H.CLINICAL:
        assert shifted[k] == pytest.approx(3.0 / rng[k], rel=1e-12)
        flat = H.joint_nrmse({j: np.full(101, ref.mean[j].mean()) for j in H.CLINICAL}, ref)[k]
        assert flat == pytest.approx(np.std(ref.mean[k]) / rng[k], rel=1e-12)
    # a mean-only reference without hip adduction reports None there
    my = H.human_reference("myoassist")
    assert H.joint_nrmse({k: np.zeros(101) for k in H.CLINICAL}, my)["hip_adduction"] is None


@pytest.fixture(scope="module")
def short_walk():
    """10 s with the shipped Drake parameter set: past the 6.7 s at which the authors' set falls."""
    overrides = list(W.load_params_file(W.DEFAULT_PARAM_SET).items())
    scn = load_scenario(W.WalkScenario, None, ["duration_s=10"] + overrides)
    return W.simulate_walk(scn)


def test_short_walk_keeps_the_trunk_up_and_alternates_steps(short_walk):
    res = short_walk
    assert not res.fell, res.fall_reason
    height = res.trunk_position[:, 1]  # model y
    assert height.min() > 1.25  # trunk COM starts at 1.325 m
    left, right = (G.heel_strike_indices(res.contact[:, k], res.log_period_s) for k in (0, 1))
    events = sorted([(i, "L") for i in left] + [(i, "R") for i in right])
    # after the initial right-foot settling, strikes alternate
    legs = [leg for _, leg in events if res.t[_] > 0.3]
    assert len(legs) >= 4 and all(a != b for a, b in zip(legs, legs[1:])), legs
    # the model keeps walking at a human speed (1.1–1.5 m/s over 10 s)
    assert 11.0 < res.distance_m < 15.0, res.distance_m
    assert res.markers_at_left_heel_strikes.shape[1:] == (7, 3)


def yaml_params(folder):
    import yaml

    return yaml.safe_load((folder / "scenario.yaml").read_text())["params"]


def test_walk_cli_writes_summary_and_gait_cycle(tmp_path):
    from walker.cli import main

    rc = main(["walk", "--duration", "2.5", "--out", str(tmp_path), "--no-replay", "--set", "steady_after_s=0.3"])
    # the default parameter set is the Drake re-tune, StepDur included
    default = W.load_params_file(W.DEFAULT_PARAM_SET)
    assert yaml_params(tmp_path)["theta0"] == default["params.theta0"] != ControllerParams().theta0
    import yaml

    assert yaml.safe_load((tmp_path / "scenario.yaml").read_text())["step_duration_s"] == default["step_duration_s"]
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for k in ("fell", "fall_time_s", "fall_reason", "duration_s", "distance_m", "speed_m_s", "cadence_steps_per_min",
              "step_length_m", "step_width_m", "stance_fraction", "n_steps", "joint_rmse_normalized", "paper"):
        assert k in s, k
    assert set(s["joint_rmse_normalized"]) == {"hip_flexion", "hip_adduction", "knee_flexion", "ankle_dorsiflexion"}
    assert s["paper"]["joint_rmse_normalized"]["hip_flexion"] == 0.085
    # the default human reference is Fukuchi 2018: all four joints, the MyoAssist comparison beside it
    assert s["human_reference"]["name"] == "fukuchi2018" and "10.7717/peerj.4640" in s["human_reference"]["citation"]
    by_ref = s["joint_rmse_normalized_by_reference"]
    assert s["joint_rmse_normalized"]["hip_adduction"] > 0.0
    assert by_ref["fukuchi2018"]["nrmse"] == s["joint_rmse_normalized"]
    assert by_ref["myoassist"]["nrmse"]["hip_adduction"] is None
    assert 0.0 <= by_ref["fukuchi2018"]["within_2sd"]["knee_flexion"] <= 1.0
    hr = s["human_range"]["cadence_steps_per_min"]
    assert hr["range"] == pytest.approx([114.7 - 11.2, 114.7 + 11.2])
    assert hr["inside"] == (hr["range"][0] <= s["cadence_steps_per_min"] <= hr["range"][1])
    rows = np.loadtxt(tmp_path / "gait_cycle.csv", delimiter=",", skiprows=1)
    assert rows.shape == (101, 9) and rows[0, 0] == 0 and rows[-1, 0] == 100
    head = (tmp_path / "joint_angles.mot").read_text().splitlines()[:7]
    assert head[5] == "endheader" and head[6].startswith("time\thip_flexion_l")


def test_walk_cli_unusable_out_is_a_clear_error(tmp_path, capsys):
    from walker.cli import main

    (tmp_path / "file").write_text("not a folder")
    assert main(["walk", "--duration", "0.01", "--no-replay", "--out", str(tmp_path / "file" / "run")]) == 2
    assert capsys.readouterr().err.startswith("walker walk: --out ")


def test_a_walk_that_reaches_the_end_of_the_ground_stops_without_a_fall(monkeypatch):
    """The spec's ground (``ground = brick``) is a 400-m brick: a long walk ends at its edge, which
    is not a fall (a 200-s walk at 1.22 m/s would otherwise "fall" off it at 162 s). Shrunk to
    2 x 4 m here. The default half-space has no edge."""
    monkeypatch.setattr(W, "GROUND_HALF_EXTENT_M", 4.0)
    overrides = list(W.load_params_file(W.DEFAULT_PARAM_SET).items())
    res = W.simulate_walk(load_scenario(W.WalkScenario, None, ["duration_s=5", "ground=brick"] + overrides))
    assert not res.fell and res.fall_reason is None
    assert res.stop_reason.startswith("reached the edge of the ground")
    assert 1.0 < res.duration_s < 3.0  # 2 m (4 m minus the 2-m margin) at ~1.2 m/s


def test_a_fall_ends_the_walk_at_the_step_it_happens():
    """Without the stance-leg force reflexes of M1 (G_GLU = G_VAS = G_SOL = 0) the knee buckles and the
    trunk drops below the 1-m stop height of MODEL_SPEC §2.8 within half a second. The simulator's
    monitor checks every step: every logged sample before the stop is still above 1 m, and the run
    ends one period after the last of them."""
    scn = load_scenario(W.WalkScenario, None, ["duration_s=2.0", "params.G_VAS=0.0", "params.G_SOL=0.0", "params.G_GLU=0.0"])
    res = W.simulate_walk(scn)
    assert res.fell and res.fall_reason.startswith("trunk height") and res.stop_reason is None
    assert 0.2 < res.fall_time_s < 1.0
    assert res.trunk_position[:, 1].min() > 1.0  # no sample below the stop height was logged
    assert res.fall_time_s - res.t[-1] == pytest.approx(scn.period_s, abs=1e-9)
    assert res.duration_s == res.fall_time_s
