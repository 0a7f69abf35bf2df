"""Named fixed-trunk settings (as_built / authors_fixed / improved) and their ingredients (issue 11)."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from walker.diagrams import build_fixed_trunk
from walker.model.params import MUSCLE_NAMES, initial_joint_angles, muscle_constants
from walker.model.scenario import ScenarioError, load_scenario
from walker.muscles.equilibrium import equilibrium_muscle_state
from walker.muscles.mtu import moment_arm_matrix, mtu_lengths, muscle_outputs
from walker.studies import reaching as R
from walker.studies.fixed_settings import authors_targets, effective_setting
from walker.studies.walking import WalkScenario
from walker.supraspinal.internal_model import ForceDistribution, distribute_forces

GAS = [MUSCLE_NAMES.index("left_GAS"), MUSCLE_NAMES.index("right_GAS")]


def test_as_built_stays_the_default_and_authors_fixed_applies_every_ingredient():
    st = effective_setting(R.ReachScenario())
    assert (st.iterations, st.exclude, st.udot_start, st.targets, st.muscle_start) == (6, (), "zero", "as_built", "slack")
    assert st.planner_integration == "explicit"
    assert effective_setting(R.ReachScenario(force_distribution="paper")).iterations == 7
    for study, ex in (("center-out", ()), ("sinusoid", ()), ("random", ("GAS",))):
        st = effective_setting(R.ReachScenario(study=study, model="authors_fixed"))
        assert (st.iterations, st.exclude, st.udot_start, st.targets) == (15, ex, "u0", "authors_recorded")
        assert st.state_estimate_tau_s == 0.01 and st.muscle_start == "slack" and st.planner_integration == "implicit"
    st = effective_setting(R.ReachScenario(study="random", model="improved"))
    assert (st.iterations, st.exclude, st.udot_start, st.muscle_start, st.state_estimate_tau_s) == (15, ("GAS",), "u0",
                                                                                                     "equilibrium", 0.0)
    # an explicit field overrides the named setting
    st = effective_setting(load_scenario(R.ReachScenario, None, ["study=random", "model=authors_fixed",
                                                                 "force_distribution_iterations=20", "distribution_exclude=none",
                                                                 "planner_integration=explicit"]))
    assert st.iterations == 20 and st.exclude == () and st.planner_integration == "explicit"
    # the walking scenario has the options, defaults as built
    w = WalkScenario()
    assert w.force_distribution_iterations == 0 and w.reflex_udot_start == "zero"


def test_bad_settings_name_the_field():
    with pytest.raises(ScenarioError, match="distribution_exclude = 'GASTRO'.*unknown muscle"):
        load_scenario(R.ReachScenario, None, ["distribution_exclude=GASTRO"])
    with pytest.raises(ScenarioError, match="not to force_distribution = nnls"):
        load_scenario(R.ReachScenario, None, ["force_distribution=nnls", "force_distribution_iterations=15"])
    with pytest.raises(ScenarioError, match="model = 'authors' is not allowed"):
        load_scenario(R.ReachScenario, None, ["model=authors"])
    with pytest.raises(ScenarioError, match="not to force_distribution = nnls"):
        load_scenario(WalkScenario, None, ["controller=block_diagram", "force_distribution=nnls",
                                           "force_distribution_iterations=15"])


def test_authors_setting_uses_the_recorded_joint_space_targets():
    tg = authors_targets()
    q0 = initial_joint_angles()[:4]
    mv = R.center_out_movements(R.ReachScenario(model="authors_fixed"))
    assert mv.targets.shape == (24, 4)
    # every second movement returns to the centre (q0 rounded to 1e-4 in their run)
    np.testing.assert_allclose(mv.targets[1::2], np.tile(np.round(q0, 4), (12, 1)), atol=2e-3)
    mv = R.sinusoid_movements(R.ReachScenario(study="sinusoid", model="authors_fixed"))
    np.testing.assert_allclose(mv.targets[0], tg["sinusoid_b"])
    np.testing.assert_allclose(mv.targets[1], tg["sinusoid_a"])
    # round offsets from q0 (hip pitch -0.5, ankle +0.3 to posture A)
    np.testing.assert_allclose(tg["sinusoid_a"][[0, 3]] - q0[[0, 3]], [-0.5, 0.3], atol=1e-6)
    scn = R.ReachScenario(study="random", model="authors_fixed")
    a, b = R.random_movements(scn, 0.3, 3), R.random_movements(scn, 0.5, 5)
    np.testing.assert_allclose(a.targets, tg["random"])  # one sequence for every movement time
    np.testing.assert_allclose(b.targets, tg["random"])


def test_distribution_with_more_applications_and_gas_left_out():
    q = initial_joint_angles()
    R8 = np.asarray(moment_arm_matrix(q))
    tau = np.array([-20.0, -15.0, 5.0, 3.0, 10.0, 8.0, -4.0, -2.0])  # hip roll: an adduction torque
    # closed form: an adduction torque on the hip roll (HAB r = 0.06 m, HAD 0.03 m) keeps the share
    # r_HAB² / (r_HAB² + r_HAD²) = 0.8 undelivered per application: residual |τ| 0.8^k (6: 26 %, 15: 3.5 %)
    for k in (1, 6, 7, 15):
        res = abs((R8 @ distribute_forces(tau, R8, k) - tau)[1])
        assert res == pytest.approx(15.0 * 0.8**k, rel=1e-9), (k, res)
    fd = ForceDistribution("as_built", iterations=15, exclude=("GAS",))
    F = fd.forces(tau, R8)
    assert np.all(F >= 0) and np.all(F[GAS] == 0.0)
    assert np.linalg.norm(R8 @ F - tau) < 0.05 * np.linalg.norm(tau)  # SOL, TA and the knee muscles make up for GAS
    with pytest.raises(ValueError, match="allowed \\[1, 1000\\]"):
        ForceDistribution("as_built", iterations=0)


def test_equilibrium_start_holds_the_asked_forces_at_rest():
    q0 = initial_joint_angles()
    rng = np.random.default_rng(0)
    mc = muscle_constants()
    F_des = np.where(rng.uniform(size=22) > 0.3, rng.uniform(0.0, 0.2, 22) * mc.F_max, 0.0)
    A, l_ce = equilibrium_muscle_state(F_des, mtu_lengths(q0))
    F, _, _, v_ce = muscle_outputs(A, l_ce, mtu_lengths(q0))
    on = F_des > 0
    np.testing.assert_allclose(F[on], F_des[on], rtol=1e-9)
    assert np.all((A >= 0.01) & (A <= 1.0))
    inside = on & (A > 0.01 + 1e-9) & (A < 1.0 - 1e-9)
    assert inside.sum() >= 10 and np.all(np.abs(v_ce[inside]) < 1e-6)  # isometric
    # at A = 1 a muscle too far from its optimal length cannot hold the force: it lengthens
    assert np.all(v_ce[on & (A >= 1.0 - 1e-9)] > 0)
    assert np.all(F[~on] == 0.0) and np.all(A[~on] == 0.01)


def _start_torque(**init):
    scn = R.ReachScenario(study="sinusoid")
    mv = R.sinusoid_movements(scn)
    fd = build_fixed_trunk(R.make_schedule(R.Movements(mv.q_start, mv.targets[:1], mv.durations[:1]), "left", True),
                           distribution_iterations=15)
    sim = Simulator(fd.diagram)
    fd.initialize(sim.get_mutable_context(), mv.q_start, **init)
    sim.AdvanceTo(0.05)
    return fd.loggers["muscle_torque"].FindLog(sim.get_context()).data()[0]  # left hip pitch, first 50 ms


def test_udot_filter_started_at_u0_removes_the_start_up_burst_in_the_diagram():
    """Measured in the replay: hip −106 N·m at 20 ms with the u̇ filter at zero state, recorded +0.4."""
    spike, settled = _start_torque(), _start_torque(udot_start="u0")
    assert spike.min() < -50.0 and np.abs(settled).max() < 25.0, (spike.min(), np.abs(settled).max())
    held = _start_torque(udot_start="u0", muscle_start="equilibrium")
    assert np.abs(held[:5]).max() > 1.0  # the muscles pull from t = 0 (slack tendons: 0 N·m)
    with pytest.raises(ValueError, match="udot_start"):
        _start_torque(udot_start="spike")


def test_walking_options_act_identically_in_the_fused_controller_and_the_block_diagram():
    """force_distribution_iterations and reflex_udot_start reach both walking controllers: the same
    trajectories to 1e-9 over 0.3 s, and not those of the as-built walk (6 applications, u̇ spike)."""
    from walker.studies import walking as W

    def run(controller, extra):
        overrides = list(W.load_params_file(W.DEFAULT_PARAM_SET).items()) + [("controller", controller)] + list(extra)
        wd, sim = W.make_simulator(load_scenario(W.WalkScenario, None, overrides))
        sim.AdvanceTo(0.3)
        return {k: lg.FindLog(sim.get_context()).data().T.copy() for k, lg in wd.loggers.items()}

    opts = [("force_distribution_iterations", 15), ("reflex_udot_start", "u0")]
    block, fused, as_built = run("block_diagram", opts), run("fused", opts), run("fused", [])
    for name in ("plant_state", "stimulation", "muscle_force"):
        np.testing.assert_allclose(fused[name], block[name], rtol=0, atol=1e-9, err_msg=name)
    # the as-built u̇ spike: stimulations in the first ms differ; forces differ once the muscles respond
    assert np.abs(as_built["stimulation"][:3] - fused["stimulation"][:3]).max() > 0.05
    assert np.abs(as_built["muscle_force"] - fused["muscle_force"]).max() > 10.0
    with pytest.raises(ScenarioError, match="needs controller = block_diagram"):
        load_scenario(W.WalkScenario, None, ["force_distribution=min_stimulation"])
