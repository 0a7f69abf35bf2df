"""Speed study (walker.studies.speed): the fit, the steady-state measures and the scenario; no walking."""
import numpy as np
import pytest

from walker.model.scenario import ScenarioError, load_scenario
from walker.studies import speed as S


def test_linear_fit_matches_a_hand_computed_regression():
    # x̄ = 2.5, ȳ = 5; Σ(x−x̄)(y−ȳ) = 9.7, Σ(x−x̄)² = 5 -> slope 1.94, intercept 5 − 1.94·2.5 = 0.15;
    # residuals 0.01, −0.13, 0.23, −0.11: SS_res = 0.082, SS_tot = 18.9 -> R² = 1 − 0.082/18.9
    f = S.linear_fit([1, 2, 3, 4], [2.1, 3.9, 6.2, 7.8])
    assert f["slope"] == pytest.approx(1.94, abs=1e-12)
    assert f["intercept"] == pytest.approx(0.15, abs=1e-12)
    assert f["r2"] == pytest.approx(1 - 0.082 / 18.9, abs=1e-12)
    assert S.linear_fit([1.0, 1.0], [1.0, 2.0])["slope"] is None  # no spread in x: no line


def test_fit_of_the_original_model_table_gives_the_papers_r2_and_range():
    """The authors' 13 historic runs (MODEL_SPEC §7.1) are the paper's Fig. 7: R² 0.9157, 0.98–1.58 m/s."""
    om = S.original_model()
    assert len(om["lean_deg"]) == len(om["speed_m_s"]) == len(om["cadence_steps_per_min"]) == 13
    assert om["fit"]["r2"] == pytest.approx(S.PAPER["r2"], abs=5e-4)
    assert min(om["speed_m_s"]) == pytest.approx(0.98, abs=0.01) and max(om["speed_m_s"]) == pytest.approx(1.58, abs=0.01)
    assert om["fit"]["slope"] > 0  # faster with more lean
    assert 6.0 <= min(om["lean_deg"]) and max(om["lean_deg"]) <= 8.5
    # and lower cadence at higher speed (the paper's remark)
    assert np.corrcoef(om["speed_m_s"], om["cadence_steps_per_min"])[0, 1] < -0.8


def _synthetic_gait(v=1.2, step=0.5, sway=0.03, t_end=20.0, v_start=0.6, t_settle=5.0):
    """Heel strikes every ``step`` s alternating left/right; the trunk moves forward at ``v_start`` before
    ``t_settle`` and ``v`` after, swaying ±``sway`` sideways (left strikes +, right −)."""
    t = np.arange(0.25, t_end, step)
    x = np.where(t < t_settle, v_start * t, v_start * t_settle + v * (t - t_settle))
    left = np.arange(len(t)) % 2 == 0
    z = np.where(left, sway, -sway)
    return t, np.column_stack([x, z]), left


def test_steady_gait_reads_speed_and_cadence_after_the_start_up():
    t, p, left = _synthetic_gait()
    g = S.steady_gait(t[left], p[left], t, settle_s=5.0)
    assert g["speed_m_s"] == pytest.approx(1.2, rel=1e-12)  # the sway cancels over whole strides
    assert g["cadence_steps_per_min"] == pytest.approx(120.0, rel=1e-12)  # 2 steps/s
    # distance over duration from t = 0 would mix in the slow start: the steady value is not that
    assert p[-1, 0] / t[-1] < 1.1
    # counting from t = 0 includes the start-up
    g0 = S.steady_gait(t[left], p[left], t, settle_s=0.0)
    assert g0["speed_m_s"] < 1.1


def test_steady_gait_follows_a_curved_path_and_reports_missing_steps():
    # a circle of radius 10 m walked at 1.0 m/s: the trunk's path length counts, not the chord
    t = np.arange(0.0, 30.0, 0.5)
    ang = t / 10.0
    p = np.column_stack([10 * np.sin(ang), 10 * (1 - np.cos(ang))])
    left = np.arange(len(t)) % 2 == 0
    g = S.steady_gait(t[left], p[left], t, settle_s=2.0)
    assert g["speed_m_s"] == pytest.approx(1.0, rel=2e-3)  # chord/arc over a 1-m stride: 1 − 0.1²/24
    none = S.steady_gait(t[left][:1], p[left][:1], t[:2], settle_s=0.0)
    assert none["speed_m_s"] is None and none["cadence_steps_per_min"] is None


def test_leans_are_a_seeded_uniform_draw_or_an_explicit_list():
    s = S.SpeedScenario()
    a, b = s.leans(), S.SpeedScenario().leans()
    assert a == b and len(a) == 13 and all(6.0 <= v <= 8.5 for v in a)
    assert load_scenario(S.SpeedScenario, None, ["seed=3"]).leans() != a
    assert load_scenario(S.SpeedScenario, None, ["leans_deg=[7.0, 7.5]"]).leans() == [7.0, 7.5]
    w = S.walk_scenario(s, 7.0)
    assert w.params.theta0 == pytest.approx(-np.radians(7.0)) and w.duration_s == s.duration_s
    with pytest.raises(ScenarioError, match="lean_min_deg"):
        load_scenario(S.SpeedScenario, None, ["lean_min_deg=9"])
    with pytest.raises(ScenarioError, match="settle_s"):
        load_scenario(S.SpeedScenario, None, ["duration_s=5", "settle_s=10"])
    with pytest.raises(ScenarioError, match="leans_deg"):
        load_scenario(S.SpeedScenario, None, ["leans_deg=[30.0]"])


def test_summary_keeps_fallen_runs_flagged_and_fits_the_others():
    runs = [dict(lean_deg=6.0, speed_m_s=1.0, cadence_steps_per_min=120.0, fell=False, fall_time_s=None, fall_reason=None),
            dict(lean_deg=7.0, speed_m_s=1.2, cadence_steps_per_min=118.0, fell=False, fall_time_s=None, fall_reason=None),
            dict(lean_deg=8.0, speed_m_s=1.4, cadence_steps_per_min=116.0, fell=False, fall_time_s=None, fall_reason=None),
            dict(lean_deg=8.5, speed_m_s=0.7, cadence_steps_per_min=130.0, fell=True, fall_time_s=12.0, fall_reason="down")]
    s = S.summarize(S.SpeedScenario(), runs)
    assert s["lean_deg"] == [6.0, 7.0, 8.0, 8.5] and s["speed_m_s"][-1] == 0.7  # kept, partial
    assert s["fell"] == [False, False, False, True]
    assert s["speed_range_m_s"] == [1.0, 1.4]  # of the runs that did not fall
    assert s["fit"]["slope"] == pytest.approx(0.2) and s["fit"]["r2"] == pytest.approx(1.0)
    assert set(s["fit"]) == {"slope", "intercept", "r2"}
    assert s["paper"]["speed_range_m_s"] == [0.98, 1.58] and s["paper"]["r2"] == pytest.approx(0.92, abs=0.005)
