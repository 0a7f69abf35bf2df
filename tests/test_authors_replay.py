"""Block-level fidelity against the authors' recorded fixed-trunk runs (issue 11, walker.studies.authors_replay).

Each test drives one of our blocks (or the open-loop muscle path) with the first seconds of a
recorded run (``walker/model/data/authors_fixed_trunk_blocks.npz``) and bounds the relative RMS error
of what it computes against what the run recorded. Bounds are ~1.5-2x the errors measured when
the replay was built (quoted beside each); the contrasts (soft limits left out, as-built
distribution, the wrong GAS choice, the u̇ start-up spike) show what each bound detects.
"""
import numpy as np
import pytest

from walker.studies import reaching as R
from walker.studies import authors_replay as rp
from walker.studies.fixed_settings import AUTHORS_EXCLUDE, authors_targets

RUNS = ("out1_muscle", "out_muscle_b", "out_rnd_m40", "out_rnd_m30")
#: GAS in the distribution as each run had it (sinusoid, centre-out: in; random: out)
EXCLUDE = {"out1_muscle": AUTHORS_EXCLUDE["sinusoid"], "out_muscle_b": AUTHORS_EXCLUDE["center-out"],
           "out_rnd_m40": AUTHORS_EXCLUDE["random"], "out_rnd_m30": AUTHORS_EXCLUDE["random"]}


@pytest.fixture(scope="module")
def runs():
    return {name: rp.load_run(name) for name in RUNS}


@pytest.fixture(scope="module")
def muscle_paths(runs):
    """Open-loop replays (first 1.2 s) with the authors' setting and three contrasts."""
    out = {}
    for name, r in runs.items():
        ex = EXCLUDE[name]
        other = () if ex else ("GAS",)
        out[name] = {
            "authors": rp.muscle_path(r, iterations=15, exclude=ex, udot_start="u0", t_end=1.2),
            "as_built": rp.muscle_path(r, iterations=6, exclude=ex, udot_start="u0", t_end=1.2),
            "other_gas": rp.muscle_path(r, iterations=15, exclude=other, udot_start="u0", t_end=1.2),
        }
        # the continuous model's holds (authors_fixed): stretch-reflex filters in first-order hold, the muscles'
        # stimulation held at its mid-period value
        out[name]["continuous"] = rp.muscle_path(r, iterations=15, exclude=ex, udot_start="u0", t_end=1.2, reflex_hold="foh",
                                                 activation_hold="midpoint")
    r = runs["out_rnd_m30"]
    for key, kw in (("reflex_foh_only", {"reflex_hold": "foh"}), ("activation_midpoint_only", {"activation_hold": "midpoint"})):
        out["out_rnd_m30"][key] = rp.muscle_path(r, iterations=15, exclude=EXCLUDE["out_rnd_m30"], udot_start="u0", t_end=1.2, **kw)
    out["out1_muscle"]["spike"] = rp.muscle_path(runs["out1_muscle"], iterations=15, udot_start="zero", t_end=0.3)
    return out


@pytest.mark.parametrize("name", RUNS)
def test_body_gives_the_recorded_acceleration_from_the_recorded_torques_and_soft_limits(runs, name):
    r = runs[name].window(1.0)
    err = rp.relative_rms(rp.body_acceleration(r), r.qdd)
    # measured (2 s): out1 0.21/0.12/0.33/2.0 %, out_muscle_b 0.06/0.12/0.19/1.7 %, out_rnd_m40 0.17/0.12/0.74/2.8 %;
    # out_rnd_m30 (1 s) 0.13/0.13/0.44/3.6 %
    assert np.all(err < [0.005, 0.005, 0.015, 0.06]), err
    # without the soft-limit torques (§2.5) hip pitch and knee are off by tens of per cent
    # (out_rnd_m30, 1 s: 14 / 26 %, its first second stays further from the limits)
    err0 = rp.relative_rms(rp.body_acceleration(r, with_limits=False), r.qdd)
    assert err0[0] > 0.1 and err0[2] > 0.2, err0


def _recorded_targets(name):
    tg = authors_targets()
    if name == "out1_muscle":
        return np.array([tg["sinusoid_b"], tg["sinusoid_a"]] * 10)
    return tg["center_out"] if name == "out_muscle_b" else tg["random"]


@pytest.mark.parametrize("name", RUNS)
def test_planner_gives_the_recorded_jerk_for_constant_joint_space_targets(runs, name):
    r = runs[name]
    _, T = rp._remaining(r)
    m = (T > 0.03) & (T < r.movement_time - 1e-3)  # outside the 0.03-s freeze and the phase reset
    cols = [0, 1, 3]  # the recorded knee jerk is 0
    err = rp.relative_rms(rp.planner_jerk(r, _recorded_targets(name))[m][:, cols], r.jerk[m][:, cols])
    assert np.all(err < 0.005), err  # measured <= 0.19 % (hip roll, out_rnd_m40; out_rnd_m30 0.11 %)


def test_as_built_sinusoid_postures_are_not_the_recorded_targets(runs):
    r = runs["out1_muscle"]
    _, T = rp._remaining(r)
    m = (T > 0.03) & (T < r.movement_time - 1e-3)
    j = rp.planner_jerk(r, np.array([R.SINUSOID_B, R.SINUSOID_A] * 10))
    err = rp.relative_rms(j[m][:, [0, 1, 3]], r.jerk[m][:, [0, 1, 3]])
    assert np.all(err > 0.1), err  # measured 19 / 30 / 19 %


def test_recovered_targets_are_the_shipped_ones(runs):
    r = runs["out_muscle_b"]
    rec = rp.recover_targets(r, decimals=None)  # 4 movements in the 2-s extract
    shipped = authors_targets()["center_out"][: len(rec)]
    np.testing.assert_allclose(rec[:, [0, 1, 3]], shipped[:, [0, 1, 3]], atol=1e-5)
    np.testing.assert_allclose(rec[:, 2], shipped[:, 2], atol=5e-3)  # knee: from d/dt of the desired acceleration


#: measured relative torque errors (0.2-1.2 s) with 15 applications and the run's GAS choice ->
#: bounds; measured on 0.2-2 s: out1 0.5/0.5/3.0/18 %, out_muscle_b 0.6/1.4/1.5/14 %, out_rnd_m40 0.7/1.4/1.1/1.6 %,
#: out_rnd_m30 0.9/1.0/1.5/2.1 % (0.2-1.2 s: 0.95/0.81/1.4/1.7 %)
TORQUE_BOUNDS = {"out1_muscle": [0.015, 0.02, 0.06, 0.3], "out_muscle_b": [0.015, 0.03, 0.04, 0.3],
                 "out_rnd_m40": [0.015, 0.03, 0.03, 0.05], "out_rnd_m30": [0.015, 0.02, 0.03, 0.04]}


@pytest.mark.parametrize("name", RUNS)
def test_muscle_path_with_15_applications_realises_the_recorded_torques(muscle_paths, name):
    err = muscle_paths[name]["authors"].relative_error(0.2)
    assert np.all(err < TORQUE_BOUNDS[name]), err


#: measured (0.2-1.2 s) with the continuous holds: out1 0.36/0.30/1.05/21.9 %, out_muscle_b 0.36/0.87/0.51/7.8 %,
#: out_rnd_m40 0.34/1.69/0.62/1.22 %, out_rnd_m30 0.43/0.39/0.62/0.80 %; with the zero-order holds (above)
#: 0.60/0.43/1.50/21.9, 0.52/1.09/1.25/13.0, 0.60/1.47/1.02/1.66, 0.95/0.81/1.40/1.66 %
CONTINUOUS_BOUNDS = {"out1_muscle": [0.007, 0.006, 0.02, 0.3], "out_muscle_b": [0.007, 0.015, 0.01, 0.12],
                     "out_rnd_m40": [0.007, 0.03, 0.012, 0.025], "out_rnd_m30": [0.008, 0.008, 0.012, 0.016]}


@pytest.mark.parametrize("name", RUNS)
def test_continuous_holds_realise_the_recorded_torques_better(muscle_paths, name):
    """Their model is continuous: the stretch reflex's filters follow the continuous ones (first-order hold)
    and the activation integrates a stimulation that moves within the period (held at its mid-period value).
    Hip pitch and knee torque errors fall by 30-60 % (ratios measured 0.41-0.70)."""
    zoh = muscle_paths[name]["authors"].relative_error(0.2)
    cont = muscle_paths[name]["continuous"].relative_error(0.2)
    assert np.all(cont < CONTINUOUS_BOUNDS[name]), cont
    assert cont[0] < 0.8 * zoh[0] and cont[2] < 0.8 * zoh[2], (cont, zoh)


def test_the_two_zero_order_holds_cancel_each_other_in_part(muscle_paths):
    """Either continuous hold alone makes the out_rnd_m30 hip torque worse than both zero-order holds
    (measured 1.39 and 1.52 % against 0.95 %; both: 0.43 %): the reflex's zero-order hold adds a lead
    (its DER(l_ce) is 1.21 v_ce) that partly offsets the activation's lag of h/2."""
    p = muscle_paths["out_rnd_m30"]
    zoh = p["authors"].relative_error(0.2)[0]
    for key in ("reflex_foh_only", "activation_midpoint_only"):
        assert p[key].relative_error(0.2)[0] > 1.2 * zoh, (key, p[key].relative_error(0.2), zoh)


@pytest.mark.parametrize("name", RUNS)
def test_as_built_6_applications_miss_the_recorded_hip_roll_torque(muscle_paths, name):
    err6 = muscle_paths[name]["as_built"].relative_error(0.2)
    err15 = muscle_paths[name]["authors"].relative_error(0.2)
    # 6 applications deliver 1 - 0.8^6 = 74 % of an adduction torque: measured 21-32 % hip-roll error
    assert err6[1] > 0.12 and err6[1] > 5 * err15[1], (err6, err15)


@pytest.mark.parametrize("name", RUNS)
def test_gas_in_or_out_of_the_distribution_as_the_run_had_it(muscle_paths, name):
    right = muscle_paths[name]["authors"].relative_error(0.2)
    wrong = muscle_paths[name]["other_gas"].relative_error(0.2)
    assert wrong[3] > 2.5 * right[3], (right, wrong)  # the ankle torque tells (measured 3-90x)


def test_udot_filter_started_at_u0_has_no_start_up_burst(muscle_paths):
    spike, settled = muscle_paths["out1_muscle"]["spike"], muscle_paths["out1_muscle"]["authors"]
    w = slice(0, 200)  # first 200 ms
    rms = lambda p: float(np.sqrt(np.mean((p.muscle_torque[w, :4] - p.recorded_torque[w, :4]) ** 2)))
    # measured: 16.7 N·m with the u̇ filter at zero state (hip −18/−49/−106 N·m at 5/10/20 ms,
    # recorded +0.8/+0.8/+0.4), 1.6 N·m started at u(0)
    assert rms(spike) > 8.0 and rms(settled) < 3.0, (rms(spike), rms(settled))
    assert spike.muscle_torque[20, 0] < -50.0 < settled.muscle_torque[20, 0]


def test_replay_rejects_unknown_runs_and_options(runs):
    with pytest.raises(KeyError, match="available"):
        rp.load_run("out9_muscle")
    with pytest.raises(ValueError, match="udot_start"):
        rp.muscle_path(runs["out1_muscle"], udot_start="spike", t_end=0.01)
    with pytest.raises(ValueError, match="unknown muscle"):
        rp.muscle_path(runs["out1_muscle"], exclude=("GASTRO",), t_end=0.01)


#: the four holds of authors_fixed set back to the as-built zero-order holds
ZERO_ORDER_HOLDS = {"reflex_hold": "zoh", "state_estimate_hold": "zoh", "torque_hold": "start", "activation_hold": "start"}


@pytest.fixture(scope="module")
def m30_closed_loop():
    """The first 20 movements of out_rnd_m30 (0.3 s each) in closed loop: the authors' setting (implicit
    planner, continuous holds), with the zero-order holds, and with the zero-order holds and the explicit
    planner (as built); their run's end postures. RMS end errors per joint [rad]."""
    scn = R.ReachScenario(study="random", model="authors_fixed")
    scn.random.movements_per_time = 20
    mv = R.random_movements(scn, 0.3, 0)
    ends = [round((i + 1) * 300) for i in range(20)]  # 1-ms samples at the movement ends
    out = {}
    for key, over in (("implicit", {}), ("zoh", ZERO_ORDER_HOLDS),
                      ("explicit_zoh", {"planner_integration": "explicit", **ZERO_ORDER_HOLDS})):
        s = R.ReachScenario(study="random", model="authors_fixed", **over)
        s.random.movements_per_time = 20
        res = R.simulate(s, mv)
        assert res["status"] == "completed", res["reason"]
        out[key] = res["joint_state"][ends, :4] - mv.targets
    t, q = R._uniform(R.authors_runs()["out_rnd_m30"])
    out["theirs"] = q[ends] - mv.targets
    return {k: np.sqrt(np.mean(v**2, axis=0)) for k, v in out.items()}


def test_explicit_planner_latency_doubles_the_end_errors_of_fast_movements(m30_closed_loop):
    """Closed loop against out_rnd_m30: with the as-built one-period planner latency the re-planning loop
    rings in the last 60 ms of a 0.3-s movement. Measured RMS end errors (hip pitch, knee) over 20
    movements, both with the zero-order holds: theirs 0.63 / 1.21 mrad, explicit 1.06 / 2.85, implicit
    0.86 / 1.71 (with the continuous holds: explicit 0.88 / 1.86, implicit 0.73 / 1.28)."""
    e = dict(m30_closed_loop)
    e["explicit"], e["implicit"] = e["explicit_zoh"], e["zoh"]
    assert e["explicit"][2] > 2.0 * e["theirs"][2], e
    assert e["implicit"][2] < 1.6 * e["theirs"][2] and e["implicit"][2] < 0.75 * e["explicit"][2], e
    assert e["implicit"][0] < 1.6 * e["theirs"][0] and e["implicit"][0] < 0.9 * e["explicit"][0], e


def test_zero_order_holds_leave_the_fast_movements_end_errors_40_percent_above_theirs(m30_closed_loop):
    """Closed loop against out_rnd_m30 (first 20 movements, 0.3 s): with the four holds of a continuous
    model (reflex and state-estimate filters in first-order hold, mid-period stimulation and muscle force)
    the knee ends within 6 % of their RMS end error, with the as-built zero-order holds 41 % above it.
    Measured (hip pitch / knee, mrad): theirs 0.63 / 1.21, continuous holds 0.73 / 1.28, zero-order 0.86 / 1.71."""
    e = m30_closed_loop
    assert e["implicit"][2] < 1.2 * e["theirs"][2] and e["zoh"][2] > 1.3 * e["theirs"][2], e
    assert e["implicit"][2] < 0.85 * e["zoh"][2] and e["implicit"][0] < 0.92 * e["zoh"][0], e
