"""The balance law's frame (walker.sensors.balance_frame): frame math against closed forms, the filter,
the option in both controllers and the scenario's checks."""
import math

import numpy as np
import pytest

from walker.model.scenario import ScenarioError, load_scenario
from walker.sensors import balance_frame as BF
from walker.sensors.layout import D_LEFT, D_RIGHT, N_BODY, N_BODY_RAW, N_WORLD, V_HEADING
from walker.sensors.vestibular import raw_sensors
from walker.studies import walking as W


def _hips(psi, half_width=0.09, centre=(0.3, 0.95, 0.02)):
    """Hip joints of a pelvis yawed LEFT by ``psi`` about +y (model axes: x forward, y up, z right)."""
    c = np.asarray(centre, float)
    z_h = np.array([math.sin(psi), 0.0, math.cos(psi)])  # the hips' rightward axis
    return c - half_width * z_h, c + half_width * z_h


@pytest.mark.parametrize("psi_deg", [-40.0, -10.0, 0.0, 15.0, 35.0])
def test_yawed_trunk_on_a_straight_path_shows_no_lateral_velocity_in_the_travel_frame(psi_deg):
    """Trunk yawed by ψ, COM moving straight along +x at 1.3 m/s: the hips' frame (§2.10) reports the
    lateral velocity v sin ψ (to the right when the hips face left), the com_velocity frame (its filter
    settled on the travel direction) reports 0 and the full speed forward."""
    psi = math.radians(psi_deg)
    p_HL, p_HR = _hips(psi)
    p_T = np.array([0.32, 1.2, 0.01])
    v_T = np.array([1.3, 0.05, 0.0])
    p_AL, p_AR = np.array([0.1, 0.08, -0.1]), np.array([0.6, 0.1, 0.12])
    hips = raw_sensors(p_T, v_T, np.zeros(3), np.eye(3), p_HL, p_HR, p_AL, p_AR)
    assert hips[V_HEADING + 2] == pytest.approx(1.3 * math.sin(psi), abs=1e-12)
    assert hips[V_HEADING] == pytest.approx(1.3 * math.cos(psi), abs=1e-12)
    raw = BF.frame_raw(1, 0.0, 1.3, 0.0, p_T, v_T, p_HL, p_HR, p_AL, p_AR)
    assert raw[6] == pytest.approx(1.3, abs=1e-12) and raw[7] == pytest.approx(0.0, abs=1e-12)
    # d in the travel frame is the world offset itself (the frame is the world's here), whatever ψ
    np.testing.assert_allclose(raw[2:6], [p_T[0] - p_AL[0], p_T[2] - p_AL[2], p_T[0] - p_AR[0], p_T[2] - p_AR[2]], atol=1e-12)
    # the com_velocity reference is the horizontal velocity
    np.testing.assert_allclose(raw[:2], [1.3, 0.0], atol=1e-15)
    # and the angle between the two frames is ψ (hips left of the frame: positive)
    assert BF.yaw_between(np.array([1.3, 0.0]), p_HL, p_HR) == pytest.approx(psi, abs=1e-12)


@pytest.mark.parametrize("psi_deg", [-30.0, 0.0, 20.0])
def test_a_frame_on_the_hips_forward_axis_reproduces_the_hips_frame(psi_deg):
    """filtered_hips with its filter settled on the hips' forward axis x_h gives exactly the §2.10 heading-frame
    d_L, d_R, v (forward and right parts), and its reference is x_h = (cos ψ, 0, −sin ψ)."""
    psi = math.radians(psi_deg)
    p_HL, p_HR = _hips(psi)
    p_T, v_T = np.array([0.31, 1.21, -0.02]), np.array([1.1, -0.1, 0.3])
    p_AL, p_AR = np.array([0.0, 0.08, -0.12]), np.array([0.55, 0.1, 0.1])
    ref = BF.frame_raw(2, 0.0, 1.0, 0.0, p_T, v_T, p_HL, p_HR, p_AL, p_AR)[:2]
    np.testing.assert_allclose(ref, [math.cos(psi), -math.sin(psi)], atol=1e-12)
    raw = BF.frame_raw(2, 0.0, 3.0 * ref[0], 3.0 * ref[1], p_T, v_T, p_HL, p_HR, p_AL, p_AR)  # |f| does not matter
    hips = raw_sensors(p_T, v_T, np.zeros(3), np.eye(3), p_HL, p_HR, p_AL, p_AR)
    np.testing.assert_allclose(raw[2:8], hips[BF.REPLACED], atol=1e-12)
    assert raw[8] == pytest.approx(0.0, abs=1e-12)  # the frame is the hips': no yaw between them


def test_frame_filter_is_the_exact_first_order_step_and_balance_sensors_replace_six_slots():
    a_f, a_s = BF.lowpass_coefficient(1.0, 1e-3), BF.lowpass_coefficient(0.01, 1e-3)
    assert a_f == pytest.approx(math.exp(-1e-3), rel=1e-15)
    s = BF.initial_state()
    raw = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.3])  # (δ, last, is not filtered)
    for _ in range(1000):  # 1 s of a constant reference: 1 − e^{−1} of the way, each filter
        s = BF.frame_step(s, raw, a_f, a_s)
    s0 = BF.initial_state()
    np.testing.assert_allclose(s[:2], raw[:2] + (s0[:2] - raw[:2]) * math.exp(-1.0), rtol=1e-9)
    np.testing.assert_allclose(s[2:], raw[2:8] + (s0[2:] - raw[2:8]) * math.exp(-100.0), atol=1e-12)
    body = np.arange(N_BODY, dtype=float) + 100.0
    out = BF.balance_sensors(body, s)
    np.testing.assert_array_equal(out[BF.REPLACED], s[2:])
    keep = np.setdiff1d(np.arange(N_BODY), BF.REPLACED)
    np.testing.assert_array_equal(out[keep], body[keep])
    assert set(BF.REPLACED) == {D_LEFT, D_LEFT + 2, D_RIGHT, D_RIGHT + 2, V_HEADING, V_HEADING + 2}
    # the start: the spec's heading (+x) and the body sensors' LPF state
    from walker.model.params import mat_file
    np.testing.assert_array_equal(BF.initial_state()[2:], mat_file("init_sensor_body")[BF.REPLACED])


def test_balance_frame_is_a_checked_scenario_choice():
    assert W.WalkScenario().balance_frame == "hips"
    s = load_scenario(W.WalkScenario, None, ["balance_frame=com_velocity", "balance_frame_tau_s=0.5"])
    assert (s.balance_frame, s.balance_frame_tau_s) == ("com_velocity", 0.5)
    with pytest.raises(ScenarioError, match="balance_frame"):
        load_scenario(W.WalkScenario, None, ["balance_frame=pelvis"])
    with pytest.raises(ScenarioError, match="balance_frame_tau_s"):
        load_scenario(W.WalkScenario, None, ["balance_frame_tau_s=0"])
    with pytest.raises(ValueError, match="balance_frame"):
        BF.frame_mode("pelvis")
    with pytest.raises(ScenarioError, match="balance_frame_max_yaw_deg"):
        load_scenario(W.WalkScenario, None, ["balance_frame_max_yaw_deg=120"])
    with pytest.raises(ValueError, match="balance_frame_max_yaw_deg"):
        BF.check_max_yaw(0.5)


def test_frame_raw_reports_the_hips_yaw_against_the_frame():
    for psi_deg in (-50.0, -5.0, 0.0, 25.0):
        psi = math.radians(psi_deg)
        p_HL, p_HR = _hips(psi)
        for frame_deg in (0.0, 30.0):
            th = math.radians(frame_deg)  # the frame's forward axis turned LEFT by th: (cos, −sin)
            raw = BF.frame_raw(1, 0.0, 2.0 * math.cos(th), -2.0 * math.sin(th), np.zeros(3), np.ones(3), p_HL, p_HR,
                               np.zeros(3), np.zeros(3))
            assert raw[8] == pytest.approx(psi - th, abs=1e-12)


def test_the_leg_direction_is_turned_into_the_hips_by_their_yaw():
    """δ = 0: the as-built law (walker.supraspinal.balance.balance_filter_inputs); δ ≠ 0: the horizontal leg
    direction (tan φ_sag, tan φ_lat) of the law in the balance frame, seen from hips yawed LEFT by δ — a leg aimed
    straight ahead (φ_lat = 0) is, for the hips, turned to the right by atan(tan φ_sag sin δ), and its forward part
    shrinks to tan φ_sag cos δ."""
    from walker.model.params import reflex_parameters
    from walker.supraspinal.balance import balance_filter_inputs, balance_gains, rotated_filter_inputs
    from walker.sensors.layout import TRUNK_ROT_LAT, TRUNK_ROT_SAG

    p = np.asarray(reflex_parameters(), float)
    s = np.zeros(N_BODY)
    s[D_LEFT], s[D_LEFT + 2], s[V_HEADING], s[V_HEADING + 2] = -0.12, 0.07, 1.25, 0.2
    s[TRUNK_ROT_SAG], s[TRUNK_ROT_LAT] = -0.05, 0.02
    for early in (True, False):
        a = rotated_filter_inputs(s, True, early, p, 0.0)
        b = balance_filter_inputs(s, True, early, p)
        np.testing.assert_allclose(a, b, atol=1e-12)
        cd, cv, cd_lat, cv_lat, swh, _ = balance_gains(early, p)
        straight = s.copy()  # v_z, d_z chosen so that φ_lat = 0
        straight[V_HEADING + 2], straight[D_LEFT + 2] = 0.0, 0.0
        phi_sag = swh + cv * straight[V_HEADING] - cd * straight[D_LEFT]
        for delta in (-0.4, 0.3):
            u_hp, u_hr = rotated_filter_inputs(straight, True, early, p, delta)
            assert u_hr - s[TRUNK_ROT_LAT] == pytest.approx(math.atan(math.tan(phi_sag) * math.sin(delta)), abs=1e-12)
            assert math.pi - (u_hp - s[TRUNK_ROT_SAG]) == pytest.approx(math.atan(math.tan(phi_sag) * math.cos(delta)),
                                                                         abs=1e-12)


@pytest.mark.parametrize("psi_deg", [-60.0, -35.0, -12.0, 0.0, 19.0, 45.0])
def test_limited_hips_is_the_hips_frame_within_the_bound_and_held_at_it_beyond(psi_deg):
    """limited_hips (bound 20°), COM moving straight along +x, hips yawed LEFT by ψ: within ±20° the frame is
    the hips' (§2.10 sensors, δ = 0); beyond, it stays 20° from the travel direction, so the law sees the
    lateral velocity v sin(±20°) instead of v sin ψ, and the leg is turned by δ = ψ ∓ 20°."""
    psi, bound = math.radians(psi_deg), math.radians(20.0)
    p_HL, p_HR = _hips(psi)
    p_T, v_T = np.array([0.3, 1.2, 0.0]), np.array([1.3, 0.0, 0.0])
    p_AL, p_AR = np.array([0.1, 0.08, -0.1]), np.array([0.6, 0.1, 0.12])
    raw = BF.frame_raw(3, bound, 1.3, 0.0, p_T, v_T, p_HL, p_HR, p_AL, p_AR)
    np.testing.assert_allclose(raw[:2], [1.3, 0.0], atol=1e-15)  # the reference: the COM velocity
    clipped = max(-bound, min(bound, psi))
    assert raw[8] == pytest.approx(psi - clipped, abs=1e-12)
    assert raw[7] == pytest.approx(1.3 * math.sin(clipped), abs=1e-12)
    if abs(psi) <= bound:
        hips = raw_sensors(p_T, v_T, np.zeros(3), np.eye(3), p_HL, p_HR, p_AL, p_AR)
        np.testing.assert_allclose(raw[2:8], hips[BF.REPLACED], atol=1e-12)
