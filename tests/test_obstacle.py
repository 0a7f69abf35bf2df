"""Obstacle avoidance: eq. (24) target mapping (paper Table 4), its window, and obstacle contact detection."""
import math

import numpy as np
import pytest

from walker.body.obstacles import ObstacleBox
from walker.model.params import N_JOINTS
from walker.model.scenario import ScenarioError, load_scenario
from walker.studies import obstacle as study
from walker.studies import walking as W
from walker.supraspinal import obstacle as O


def test_eq24_against_hand_computed_targets():
    """θ̃ = α h_o + c with Table 4 (rad/m, rad), Geyer joint convention, absolute angles."""
    # step over, h_o = 0.30 m: hip 2.3899 - 1.5832*0.3, knee 2.3085 - 3.6941*0.3, ankle 1.25 (alpha 0)
    hp, hr, k, a = O.eq24_targets("over", 0.30)
    assert hp == pytest.approx(1.91494, abs=1e-12)
    assert k == pytest.approx(1.20027, abs=1e-12)
    assert a == pytest.approx(1.25, abs=1e-12)
    assert math.isnan(hr)  # hip roll keeps the balance law
    # more flexion with height: 110 deg hip, 69 deg knee at 0.30 m (Geyer: 180 = straight)
    assert math.degrees(hp) == pytest.approx(109.72, abs=0.01) and math.degrees(k) == pytest.approx(68.77, abs=0.01)
    # h_o = 0: the constants c
    np.testing.assert_allclose(O.eq24_targets("over", 0.0)[[0, 2, 3]], [2.3899, 2.3085, 1.25], rtol=0, atol=1e-15)
    # step around, h_o = 0.15 m: hip roll -1.2*0.15 = -0.18 rad (adduction = medial), +0.18 lateral
    t = O.eq24_targets("around", 0.15, "medial")
    assert t[1] == pytest.approx(-0.18, abs=1e-12) and np.all(np.isnan(t[[0, 2, 3]]))
    assert O.eq24_targets("around", 0.15, "lateral")[1] == pytest.approx(0.18, abs=1e-12)
    with pytest.raises(ValueError, match="h_o"):
        O.eq24_targets("over", -0.1)
    with pytest.raises(ValueError, match="strategy"):
        O.eq24_targets("under", 0.1)


def _balance_target(left_stance):
    tgt = np.arange(3 * N_JOINTS, dtype=float) + 100.0  # recognisable as-built values
    return tgt, tgt.copy()


@pytest.mark.parametrize("trail", [False, True])
def test_override_only_in_early_swing_of_the_scheduled_steps(trail):
    """Step 7 (left swing, phase id 14): only its early swing (and, with trail, step 8's, phase 16) changes,
    only the swing leg's angle slots, not velocities/accelerations; the stance leg never."""
    ov = O.override_vector(7, "over", 0.25, trail=trail)
    hp, _, k, a = O.eq24_targets("over", 0.25)
    for phase in range(10, 22):
        for early in (True, False):
            left_stance = (phase // 2) % 2 == 0  # even steps swing the right leg (left in stance)
            tgt, ref = _balance_target(left_stance)
            O.apply_override(tgt, float(phase), left_stance, early, ov)
            active = early and (phase == 14 or (trail and phase == 16))
            if not active:
                np.testing.assert_array_equal(tgt, ref)
                continue
            first = 4 if left_stance else 0
            expect = ref.copy()
            expect[first], expect[first + 2], expect[first + 3] = hp, k, a  # hip roll slot kept
            np.testing.assert_array_equal(tgt, expect)
    # phase 14 is a LEFT swing (right stance): slots 0..3
    tgt, ref = _balance_target(False)
    O.apply_override(tgt, 14.0, False, True, ov)
    assert tgt[0] == hp and tgt[4] == ref[4]
    # off = no change anywhere
    tgt, ref = _balance_target(True)
    O.apply_override(tgt, 14.0, True, True, O.OVERRIDE_OFF)
    np.testing.assert_array_equal(tgt, ref)


def test_trail_leg_passes_on_the_same_side_when_stepping_around():
    ov = O.override_vector(4, "around", 0.10, "medial")
    assert ov[0] == 8.0 and ov[5] == 10.0
    assert ov[2] == pytest.approx(-1.2 * 0.10) and ov[7] == pytest.approx(+1.2 * 0.10)  # lead adducts, trail abducts


def test_ladder_and_largest_cleared():
    assert study.ladder([0.15, 0.2, 0.25], 0.05, 0.4) == [0.15, 0.2, 0.25, 0.3, 0.35, 0.4]
    assert study.ladder([0.05, 0.1], 0.0, 0.4) == [0.05, 0.1]
    tr = [{"size_m": s, "cleared": c} for s, c in ((0.15, True), (0.2, True), (0.25, False), (0.3, True))]
    assert study.largest_cleared(tr) == 0.2
    assert study.largest_cleared([{"size_m": 0.15, "cleared": False}]) is None
    with pytest.raises(ScenarioError, match="margin_m"):
        load_scenario(study.ObstacleScenario, None, ["margin_m=0.5"])


def test_obstacle_box_bounds():
    with pytest.raises(ValueError, match="height"):
        ObstacleBox(0.0, 0.0, 0.05, 0.0, 0.2)


def _scenario():
    return load_scenario(W.WalkScenario, None, list(W.load_params_file(W.DEFAULT_PARAM_SET).items()))


def _walk_with_box(box, t_end):
    wd, sim = W.make_simulator(_scenario(), obstacles=[box])
    sim.AdvanceTo(t_end)
    return wd, sim


@pytest.fixture(scope="module")
def hit_and_miss():
    """The first 0.45 s of the default walk: the right foot swings forward from x = -0.53 m at t = 0
    (MODEL_SPEC §2.9) on the right (z ~ +0.1 m); a 0.3-m-high wall across its path at x = -0.1 m,
    and the same box 5 m ahead."""
    hit = ObstacleBox(x=-0.1, z=0.1, depth=0.05, height=0.30, width=0.30)
    miss = ObstacleBox(x=5.0, z=0.1, depth=0.05, height=0.30, width=0.30)
    return {name: _walk_with_box(box, 0.45) for name, box in (("hit", hit), ("miss", miss))}


def test_contact_detection_reports_a_touch_of_a_box_in_the_swing_path(hit_and_miss):
    wd, sim = hit_and_miss["hit"]
    s = wd.obstacle_monitor.summary()
    assert s["touched"]
    assert s["peak_part"] in ("right_foot", "right_shank")
    assert 0.0 < s["first_touch_s"] < 0.45
    assert s["peak_force_N"] > 50.0  # a real collision, not a graze of the solver's tolerance
    assert s["min_clearance_m"] < 0.0  # the foot/shank box penetrated the wall's surface


def test_contact_detection_reports_nothing_for_a_box_far_away(hit_and_miss):
    wd, sim = hit_and_miss["miss"]
    s = wd.obstacle_monitor.summary()
    assert not s["touched"] and s["peak_force_N"] == 0.0 and s["first_touch_s"] is None
    # clearance is the distance to the far box: about 5 m minus the walker's reach
    assert 4.0 < s["min_clearance_m"] < 5.5


def test_a_far_box_leaves_the_walk_unchanged(hit_and_miss):
    """Limb boxes touch only obstacles: with a box out of reach, the walk equals the plain walk."""
    wd, sim = hit_and_miss["miss"]
    wd0, sim0 = W.make_simulator(_scenario())
    sim0.AdvanceTo(0.45)
    x = wd.plant.GetPositionsAndVelocities(wd.plant.GetMyContextFromRoot(sim.get_context()))
    x0 = wd0.plant.GetPositionsAndVelocities(wd0.plant.GetMyContextFromRoot(sim0.get_context()))
    np.testing.assert_allclose(x, x0, rtol=0, atol=1e-9)
