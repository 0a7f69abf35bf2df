"""Single blocks driven alone (walker.studies.blockwise) against their closed forms (MODEL_SPEC §3.3, §4.2,
§5, §6.4)."""
import numpy as np
import pytest

from walker.model.params import JOINT_NAMES, MUSCLE_NAMES, initial_joint_angles, muscle_constants
from walker.studies import blockwise as B

MC = muscle_constants()


def test_muscle_surface_is_the_hill_law():
    s = B.muscle_surface("left_SOL", fiber_length_rel=np.linspace(0.5, 1.3, 9), load=np.linspace(0.05, 1.45, 8))
    i = MUSCLE_NAMES.index("left_SOL")
    lt = s.fiber_length_rel
    f_l = np.exp(np.log(MC.c) * np.abs((lt - 1.0) / MC.w) ** 3)
    np.testing.assert_allclose(s.force_length, f_l, rtol=1e-12)
    load = np.broadcast_to(np.linspace(0.05, 1.45, 8), lt.shape)
    # the tendon carries F_se = r A f_l F_max by construction; the block's force is F_max f_se
    np.testing.assert_allclose(s.force_rel, load * s.activation * f_l, rtol=1e-9)
    plain = (lt > 1.0 - MC.w) & (lt <= 1.0)
    assert plain.sum() >= 16
    fv, v = s.force_velocity[plain], s.fiber_velocity_rel[plain]
    np.testing.assert_allclose(fv, load[plain], rtol=1e-9)  # F = F_max A f_l f_v
    # the force-velocity law of §3.3: concentric f_v = (1 + ṽ)/(1 − K ṽ); eccentric, x = (f_v − N)/(N − 1),
    # ṽ = (x + 1)/(1 − 7.56 K x)
    conc = fv <= 1.0
    np.testing.assert_allclose((1.0 + v[conc]) / (1.0 - MC.K * v[conc]), fv[conc], rtol=1e-9)
    x = (fv[~conc] - MC.N) / (MC.N - 1.0)
    np.testing.assert_allclose(v[~conc], (x + 1.0) / (1.0 - 7.56 * MC.K * x), rtol=1e-9)
    assert np.all(v[conc] <= 1e-12) and np.all(v[~conc] > 0.0)  # shortening below, lengthening above isometric load


def test_isometric_step_activation_is_first_order_and_force_settles_at_the_force_length_value():
    r = B.muscle_step_response("left_SOL", before=0.01, after=1.0, t_step=0.05, t_end=0.4)
    k0 = int(round(0.05 / 1e-3))
    np.testing.assert_allclose(r.activation[:k0 + 1], MC.pre_A, rtol=1e-12)  # S = A0 = 0.01 before
    t = r.t[k0:] - r.t[k0]
    np.testing.assert_allclose(r.activation[k0:], 1.0 + (MC.pre_A - 1.0) * np.exp(-t / MC.tau_act), rtol=1e-9, atol=1e-12)
    assert np.all(np.diff(r.force[k0:]) >= -1e-9)  # the force rises monotonically
    i = MUSCLE_NAMES.index("left_SOL")
    lt = r.fiber_length[-1] / MC.l_opt[i]
    f_l = np.exp(np.log(MC.c) * abs((lt - 1.0) / MC.w) ** 3)
    # after 0.35 s (35 τ_A) the fibre has come to rest: F = F_max A f_l (f_v = 1), to 1 %
    assert r.force[-1] == pytest.approx(MC.F_max[i] * r.activation[-1] * f_l, rel=0.01)


def test_stretch_reflex_ramp_follows_its_law():
    commands = (0.08, 0.11)  # both above the 0.001 floor throughout
    rr = B.stretch_reflex_ramp("left_VAS", commands=commands, stretch_m=0.02, ramp_s=(0.05, 0.25), t_end=0.35)
    h, a = 1e-3, np.exp(-1e-3 / 0.0025)
    v = 0.02 / 0.2
    for c, u in enumerate(commands):
        k = int(round(0.2 / h))  # 0.15 s (60 τ) into the ramp: the filters lag the ramp by v h / (1 − a)
        expect = MC.K_l * (u + rr.fiber_length[k] - v * h / (1.0 - a)) + MC.K_v * v - MC.h
        assert rr.stimulation[c, k] == pytest.approx(expect, abs=1e-9)
        k = len(rr.t) - 1  # held after the ramp
        assert rr.stimulation[c, k] == pytest.approx(MC.K_l * (u + rr.fiber_length[k]) - MC.h, abs=1e-6)
    # descending modulation: a larger command shifts the response up by K_l Δu
    np.testing.assert_allclose(rr.stimulation[1] - rr.stimulation[0], MC.K_l * 0.03, atol=1e-9)


def test_planner_replans_after_a_kick_and_arrives():
    p = B.planner_replan("left_hip_pitch", movement=0.4, duration=0.5, kick_time=0.2, kick=1.0)
    k = int(round(0.5 / 1e-3))
    assert abs(p.q_undisturbed[k] - p.target) < 1e-3
    assert abs(p.q[k] - p.target) < 1e-3  # re-planned: arrives despite the kick
    # a fixed plan would end off by kick·(T − t_kick) = 0.3 rad; re-planning removes all but a hundredth of it
    assert abs(p.q_not_replanned[k] - p.target) > 0.29 and abs(p.q[k] - p.target) < 0.003
    # undisturbed, the ideal joint follows the minimum-jerk quintic q0 + Δ(10s³ − 15s⁴ + 6s⁵) (to 1 % of Δ)
    q0 = initial_joint_angles()[JOINT_NAMES.index("left_hip_pitch")]
    s = np.clip(p.t / 0.5, 0.0, 1.0)
    np.testing.assert_allclose(p.q_undisturbed, q0 + 0.4 * (10 * s**3 - 15 * s**4 + 6 * s**5), atol=0.004)


def test_stance_block_alone_reproduces_the_in_loop_output():
    walk = B.record_walk(0.3)
    for leg in ("left", "right"):
        r = B.replay_stance(walk, leg)
        np.testing.assert_array_equal(r.stimulation, r.recorded_stimulation)
        np.testing.assert_allclose(r.stimulation, np.clip(r.modules.sum(axis=1), 0.01, 1.0), rtol=0, atol=1e-12)
    assert np.ptp(r.stimulation) > 0.1  # the check is not of a constant


def test_unknown_names_are_clear_errors():
    with pytest.raises(ValueError, match="unknown muscle 'left_XYZ'; one of left_HAB"):
        B.muscle_step_response("left_XYZ")
    with pytest.raises(ValueError, match="unknown joint"):
        B.planner_replan("left_elbow")
