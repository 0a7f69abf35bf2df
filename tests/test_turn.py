"""Direction control: the heading block alone from its ports (closed form), the study's measures."""
import numpy as np
import pytest

from walker.model.params import N_JOINTS_LEG
from walker.model.scenario import ScenarioError, load_scenario
from walker.sensors.layout import N_WORLD
from walker.supraspinal.heading import HEADING_SLOT, LEFT_TURN_LATERAL, HeadingControl, heading_offset, wrap_angle
from walker.studies import turn as T

HIP_ROLL_LEFT, HIP_ROLL_RIGHT = 1, N_JOINTS_LEG + 1


def _drive(block, psi_deg, left_stance, target):
    ctx = block.CreateDefaultContext()
    ws = np.zeros(N_WORLD)
    ws[HEADING_SLOT] = np.radians(psi_deg)
    ws[HEADING_SLOT - 1] = 0.3  # the other Euler angles do not matter
    ws[HEADING_SLOT + 1] = -0.2
    block.GetInputPort("target").FixValue(ctx, target)
    block.GetInputPort("world_sensors").FixValue(ctx, ws)
    block.GetInputPort("left_stance").FixValue(ctx, [1.0 if left_stance else 0.0])
    return block.GetOutputPort("target").Eval(ctx), block.GetOutputPort("offset").Eval(ctx)[0]


@pytest.mark.parametrize("psi_deg", [-10.0, 0.0, 19.0, 24.9, 25.1, 30.0, 34.9, 35.1, 50.0, 200.0])
@pytest.mark.parametrize("left_stance", [True, False])
def test_heading_block_switches_the_offset_outside_the_band_with_the_sign_of_each_side(psi_deg, left_stance):
    """δ = Δ sgn(e) for |e| > b, else 0 (e = ψ_d − ψ wrapped); the right swing leg's hip roll gets +σδ,
    the left swing leg's −σδ, nothing else changes."""
    offset, band, desired = 0.08, 5.0, 30.0
    block = HeadingControl(offset, np.radians(band), np.radians(desired))
    target = np.linspace(-1.0, 2.0, 24)
    out, delta = _drive(block, psi_deg, left_stance, target)
    e = (desired - psi_deg + 180.0) % 360.0 - 180.0
    expected_delta = 0.0 if abs(e) <= band else offset * np.sign(e)
    assert delta == pytest.approx(expected_delta, abs=1e-15)
    want = target.copy()
    if left_stance:  # the right leg swings
        want[HIP_ROLL_RIGHT] += LEFT_TURN_LATERAL * expected_delta
    else:
        want[HIP_ROLL_LEFT] -= LEFT_TURN_LATERAL * expected_delta
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)
    changed = np.flatnonzero(out != target)
    assert set(changed) <= ({HIP_ROLL_RIGHT} if left_stance else {HIP_ROLL_LEFT})
    assert (len(changed) == 1) == (expected_delta != 0.0)


def test_a_left_turn_moves_both_swing_feet_to_the_same_side():
    """σ acts on the lateral (pre-leg-sign) target: in joint angles (abduction-positive) the two legs get
    opposite signs, so the placement shifts the same way for both feet."""
    block = HeadingControl(0.1, 0.0, np.radians(45.0))
    target = np.zeros(24)
    right_swing, _ = _drive(block, 0.0, True, target)
    left_swing, _ = _drive(block, 0.0, False, target)
    assert right_swing[HIP_ROLL_RIGHT] == pytest.approx(LEFT_TURN_LATERAL * 0.1)
    assert left_swing[HIP_ROLL_LEFT] == pytest.approx(-LEFT_TURN_LATERAL * 0.1)
    # heading above the target: a right turn, the opposite offsets
    right_swing, _ = _drive(block, 60.0, True, target)
    assert right_swing[HIP_ROLL_RIGHT] == pytest.approx(-LEFT_TURN_LATERAL * 0.1)


def test_wrap_and_switching_law_in_closed_form():
    assert wrap_angle(np.radians(340.0)) == pytest.approx(np.radians(-20.0))
    assert wrap_angle(np.radians(-190.0)) == pytest.approx(np.radians(170.0))
    # across ±180 deg the short way round decides: from −170 to +170 deg is a right turn
    assert heading_offset(np.radians(-170.0), np.radians(170.0), 0.1, np.radians(5.0)) == -0.1
    assert heading_offset(0.0, np.radians(4.0), 0.1, np.radians(5.0)) == 0.0
    assert heading_offset(0.0, np.radians(6.0), 0.1, np.radians(5.0)) == 0.1
    assert heading_offset(0.0, np.radians(-6.0), 0.1, np.radians(5.0)) == -0.1
    with pytest.raises(ValueError, match="offset"):
        HeadingControl(-0.1, 0.1)


def test_heading_measures_on_a_synthetic_turn():
    """A walker that turns at 2 deg/s from 0 to 30 deg and then holds 30 deg with a ±4 deg yaw swing per stride."""
    t = np.arange(0.0, 40.0, 0.01)
    base = np.minimum(2.0 * t, 30.0)
    psi = np.radians(base + 4.0 * np.sin(2 * np.pi * t / 1.0))  # 1-s strides
    v = 1.2
    ang = np.radians(base)
    xy = np.column_stack([np.cumsum(v * 0.01 * np.cos(ang)), np.cumsum(v * 0.01 * np.sin(ang))])
    xy -= xy[0]
    strides = np.arange(0.0, 40.0, 1.0)
    m = T.heading_measures(t, psi, xy, strides, 30.0, tol_deg=2.5)
    assert m["reached"]
    # the stride mean ending at b averages base over the samples of [b − 1, b) (the sine averages out): 26.99 deg
    # at b = 14 (3.01 off), 28.99 deg at b = 15: reached at 15 s
    assert m["time_to_reach_s"] == pytest.approx(15.0)
    assert m["distance_to_reach_m"] == pytest.approx(1.2 * 15.0, rel=0.01)
    # after reaching: the sampled heading swings |4 sin|, mean 2/pi * 4 = 2.55 deg (plus the last ramp stride)
    assert m["hold_error_deg"] == pytest.approx(8 / np.pi, abs=0.15)
    assert m["hold_error_stride_deg"] < 0.2 and m["max_stride_error_after_deg"] == pytest.approx(30 - 28.99, abs=0.02)
    miss = T.heading_measures(t, psi, xy, strides, 60.0, tol_deg=3.0)
    assert not miss["reached"] and miss["time_to_reach_s"] is None and miss["hold_error_deg"] is None


def test_turn_scenario_requires_the_controller_on_and_bounded_targets():
    s = T.TurnScenario()
    assert s.targets_deg == [0.0, 15.0, 30.0, 45.0] and s.duration_s == 100.0 and s.walk.heading_offset_rad > 0
    w = T.walk_scenario(s, -15.0)
    assert w.heading_target_deg == -15.0 and w.duration_s == 100.0
    with pytest.raises(ScenarioError, match="heading_offset_rad"):
        load_scenario(T.TurnScenario, None, ["walk.heading_offset_rad=0"])
    with pytest.raises(ScenarioError, match="targets_deg"):
        load_scenario(T.TurnScenario, None, ["targets_deg=[120.0]"])


# ------------------------------------------------------------------------ the proportional law (option)
from walker.supraspinal.heading import YAW_RATE_SLOT, heading_rate, proportional_offset  # noqa: E402


def test_proportional_law_in_closed_form_sign_saturation_and_damping():
    """δ = clip(K e − K_r ψ̇, −Δ, Δ), e = wrap(ψ_d − ψ): positive = turn left (heading right of the target),
    the turn rate toward the target lowers it, the saturation bounds it."""
    K, Kr, sat = 0.06, 0.5, 0.03
    r = np.radians
    # 10 deg short of a 30-deg target, not turning: 0.06 * 0.1745 = 0.01047 rad, to the left
    assert proportional_offset(r(20.0), 0.0, r(30.0), K, Kr, sat) == pytest.approx(0.06 * r(10.0), rel=1e-12)
    # the same past the target: to the right
    assert proportional_offset(r(40.0), 0.0, r(30.0), K, Kr, sat) == pytest.approx(-0.06 * r(10.0), rel=1e-12)
    # turning left at 0.01 rad/s toward the target: 0.010472 - 0.005 = 0.005472
    assert proportional_offset(r(20.0), 0.01, r(30.0), K, Kr, sat) == pytest.approx(0.06 * r(10.0) - 0.005, rel=1e-12)
    # on the target but turning left at 0.02 rad/s: damping alone asks for a right turn, -0.01
    assert proportional_offset(r(30.0), 0.02, r(30.0), K, Kr, sat) == pytest.approx(-0.01, rel=1e-12)
    # 45 deg short: 0.0471 saturates at 0.03; 45 deg past: -0.03; a large rate saturates too
    assert proportional_offset(0.0, 0.0, r(45.0), K, Kr, sat) == sat
    assert proportional_offset(r(45.0), 0.0, 0.0, K, Kr, sat) == -sat
    assert proportional_offset(r(30.0), -1.0, r(30.0), K, Kr, sat) == sat
    # across +-180 deg the short way round: from -170 to +170 is 20 deg to the right
    assert proportional_offset(r(-170.0), 0.0, r(170.0), K, 0.0, sat) == pytest.approx(-0.06 * r(20.0), rel=1e-9)
    # the filtered derivative: (psi - x) / tau
    assert heading_rate(0.3, 0.2, 1.0 / 0.5) == pytest.approx(0.2, rel=1e-12)


def _drive_prop(block, ws_heading, ws_rate, left_stance, target, filter_state=None):
    ctx = block.CreateDefaultContext()
    ws = np.zeros(N_WORLD)
    ws[HEADING_SLOT], ws[YAW_RATE_SLOT] = ws_heading, ws_rate
    block.GetInputPort("target").FixValue(ctx, target)
    block.GetInputPort("world_sensors").FixValue(ctx, ws)
    block.GetInputPort("left_stance").FixValue(ctx, [1.0 if left_stance else 0.0])
    if filter_state is not None:
        ctx.get_mutable_discrete_state(0).SetAtIndex(0, filter_state)
    return ctx, block.GetOutputPort("target").Eval(ctx), block.GetOutputPort("offset").Eval(ctx)[0]


def test_proportional_block_from_its_ports_with_the_sensed_and_the_filtered_turn_rate():
    r = np.radians
    target = np.linspace(-1.0, 2.0, 24)
    # tau = 0: the sensed yaw rate w_T_y; heading 10 deg, target 30 deg, turning left at 0.04 rad/s
    b = HeadingControl(0.05, 0.0, r(30.0), law="proportional", gain=0.08, rate_gain=0.3, rate_tau=0.0)
    assert b.num_discrete_state_groups() == 0
    _, out, d = _drive_prop(b, r(10.0), 0.04, True, target)
    want = 0.08 * r(20.0) - 0.3 * 0.04  # 0.02793 - 0.012 = 0.01593 rad (left)
    assert d == pytest.approx(want, rel=1e-12)
    assert out[HIP_ROLL_RIGHT] - target[HIP_ROLL_RIGHT] == pytest.approx(LEFT_TURN_LATERAL * want, rel=1e-12)
    np.testing.assert_array_equal(np.delete(out, HIP_ROLL_RIGHT), np.delete(target, HIP_ROLL_RIGHT))
    _, out, _ = _drive_prop(b, r(10.0), 0.04, False, target)  # the left leg swings: the opposite joint sign
    assert out[HIP_ROLL_LEFT] - target[HIP_ROLL_LEFT] == pytest.approx(-LEFT_TURN_LATERAL * want, rel=1e-12)
    # tau = 0.5 s: the rate is (psi - x)/tau of the filter state x, the sensed rate is ignored
    b = HeadingControl(0.05, 0.0, r(30.0), law="proportional", gain=0.08, rate_gain=0.3, rate_tau=0.5, period=1e-3)
    assert b.num_discrete_state_groups() == 1
    assert b.CreateDefaultContext().get_discrete_state(0).get_value()[0] == pytest.approx(-0.0029568296, abs=1e-9)
    ctx, _, d = _drive_prop(b, r(10.0), 5.0, True, target, filter_state=r(9.0))
    rate = r(1.0) / 0.5
    assert b.GetOutputPort("turn_rate").Eval(ctx)[0] == pytest.approx(rate, rel=1e-9)
    assert d == pytest.approx(0.08 * r(20.0) - 0.3 * rate, rel=1e-9)
    # one period of the filter: x' = a x + (1 - a) psi, a = exp(-h / tau)
    a = np.exp(-1e-3 / 0.5)
    nxt = b.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).get_value()[0]
    assert nxt == pytest.approx(a * r(9.0) + (1 - a) * r(10.0), rel=1e-12)
    # saturated: 50 deg short (0.08 * 0.873 = 0.070 rad), not turning
    _, _, d = _drive_prop(b, r(-20.0), 0.0, True, target, filter_state=r(-20.0))
    assert d == 0.05
    with pytest.raises(ValueError, match="law"):
        HeadingControl(0.05, 0.0, law="pid")
    with pytest.raises(ValueError, match="rate_gain"):
        HeadingControl(0.05, 0.0, law="proportional", gain=0.1, rate_gain=-1.0)


def test_turn_scenario_with_the_proportional_law_needs_a_gain():
    s = load_scenario(T.TurnScenario, None, ["walk.heading_law=proportional", "walk.heading_gain=0.05"])
    c = T.controller_summary(s.walk)
    assert c["heading_law"] == "proportional" and c["heading_gain"] == 0.05 and "heading_band_deg" not in c
    with pytest.raises(ScenarioError, match="heading_gain"):
        load_scenario(T.TurnScenario, None, ["walk.heading_law=proportional", "walk.heading_gain=0"])
    with pytest.raises(ScenarioError, match="heading_law"):
        load_scenario(T.TurnScenario, None, ["walk.heading_law=pid"])


def test_hold_error_is_the_mean_absolute_error_of_the_samples_after_reaching():
    """Hand computation: 10 deg short until 4.995 s, then 2 deg past the target, except 4 deg short for 1 s
    (10.005-11.005 s). The stride [5, 6) s is the first within 3 deg: reached at 6 s; after it 1400 samples,
    100 of them 4 deg off and 1300 of them 2 deg off: hold error (100*4 + 1300*2)/1400 = 2.142857 deg."""
    t = np.arange(2000) * 0.01
    err = np.where(t < 4.995, -10.0, 2.0)
    err[(t >= 10.005) & (t < 11.005)] = -4.0
    target = 45.0
    psi = np.radians(target + err)
    xy = np.column_stack([1.3 * t, np.zeros_like(t)])
    m = T.heading_measures(t, psi, xy, np.arange(0.0, 21.0, 1.0), target, tol_deg=3.0)
    assert m["reached"] and m["time_to_reach_s"] == 6.0
    assert m["distance_to_reach_m"] == pytest.approx(1.3 * 6.0, rel=1e-9)
    assert m["hold_error_deg"] == pytest.approx((100 * 4.0 + 1300 * 2.0) / 1400, rel=1e-9)
    # over the stride means after reaching (strides ending at 6..19 s): the one ending at 11 s averages 1 sample
    # at +2 and 99 at -4 (-3.94), the next 1 at -4 and 99 at +2 (1.94), the other 12 are 2 deg off
    assert m["hold_error_stride_deg"] == pytest.approx((12 * 2.0 + 3.94 + 1.94) / 14, rel=1e-9)
    assert m["max_stride_error_after_deg"] == pytest.approx(3.94, rel=1e-9)
