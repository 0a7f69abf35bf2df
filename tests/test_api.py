"""The Python API: ``import walker`` is cheap, the builders add into a caller's builder, log block
outputs by name (checked against the Hill model's closed form), export the free inputs; the README's
example runs."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_import_walker_does_not_import_drake():
    code = "import sys, walker; assert 'pydrake' not in sys.modules and 'numba' not in sys.modules; print(len(walker.__all__))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert int(out.stdout) > 30


def test_every_export_resolves():
    import walker

    for name in walker.__all__:
        assert getattr(walker, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        walker.nonsense  # noqa: B018


@pytest.fixture(scope="module")
def walked():
    """0.2 s of the default walk, block diagram added into a caller's builder, three block outputs logged by name."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    import walker

    scn = walker.walk_scenario("drake", duration_s=0.2, controller="block_diagram")
    builder = DiagramBuilder()
    w = walker.build_walker(builder=builder, log=["muscles.force", ("muscles", "activation"), "muscles.force_length",
                                                  "muscles.force_velocity", "muscles.fiber_length", "joint_torque.sum"],
                            external_torque=True, **walker.build_options(scn))
    assert w.diagram is None and set(w.inputs) == {"applied_spatial_force", "joint_torque"}
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    tau_ext = np.array([1.0, -2.0, 3.0, -4.0, 5.0, -6.0, 7.0, -8.0])
    w.inputs["joint_torque"].FixValue(w.layers["body"].GetMyMutableContextFromRoot(ctx), tau_ext)
    w.initialize(ctx, **walker.initial_options(scn))
    sim.AdvanceTo(scn.duration_s)
    logs = {k: lg.FindLog(ctx) for k, lg in w.loggers.items()}
    return w, sim, tau_ext, logs


def test_named_logs_have_the_signal_shape(walked):
    _, _, _, logs = walked
    n = logs["muscles.force"].num_samples()
    assert n == 201  # 0, 1 ms, ..., 0.2 s
    for key in ("muscles.force", "muscles.activation", "muscles.force_length", "muscles.force_velocity", "muscles.fiber_length"):
        assert logs[key].data().shape == (22, n), key
    assert logs["joint_torque.sum"].data().shape == (8, n)
    # the named log and the walk's own logger read the same signal
    np.testing.assert_array_equal(logs["muscles.force"].data(), logs["muscle_force"].data())


def test_logged_force_is_the_hill_law_of_the_logged_state(walked):
    """F = F_max (f_v (A f_l + f_pe) − f_be) (MODEL_SPEC §3.3, f_v defined by it), with f_l, f_pe and f_be
    the closed forms of the logged fibre length; in the plain range (1 − w < l̃ ≤ 1) F = F_max A f_l f_v."""
    from walker.model.params import muscle_constants

    mc = muscle_constants()
    _, _, _, logs = walked
    F, A, fl, fv, lce = (logs[k].data() for k in ("muscles.force", "muscles.activation", "muscles.force_length",
                                                  "muscles.force_velocity", "muscles.fiber_length"))
    Fmax, lt = mc.F_max[:, None], lce / mc.l_opt[:, None]
    np.testing.assert_allclose(fl, np.exp(np.log(mc.c) * np.abs((lt - 1.0) / mc.w) ** 3), rtol=1e-12)
    f_pe = np.where(lt > 1.0, ((lt - 1.0) / mc.w) ** 2, 0.0)
    f_be = np.where(lt < 1.0 - mc.w, ((lt - (1.0 - mc.w)) / (0.5 * mc.w)) ** 2, 0.0)
    np.testing.assert_allclose(F, Fmax * (fv * (A * fl + f_pe + 2.22e-16) - f_be), rtol=0, atol=1e-9 * Fmax.max())
    plain = (lt > 1.0 - mc.w) & (lt <= 1.0)
    assert plain.sum() > 1000 and (F[plain] > 10.0).sum() > 100  # the check covers active muscles
    np.testing.assert_allclose(F[plain], (Fmax * A * fl * fv)[plain], rtol=1e-9, atol=1e-9)


def test_external_joint_torque_is_added_to_muscle_and_limit_torques(walked):
    w, sim, tau_ext, logs = walked
    ctx = sim.get_context()
    from walker.body.plant import joint_limit_torque

    muscle = w.core.torques.GetOutputPort("joint_torque").Eval(w.core.torques.GetMyContextFromRoot(ctx))
    q, qd = w.body.get_joint_state(w.plant.GetMyContextFromRoot(ctx))
    total = logs["joint_torque.sum"].data()[:, -1]  # the body's joint-torque sum at the end state
    np.testing.assert_allclose(total, muscle + joint_limit_torque(q, qd) + tau_ext, rtol=1e-12, atol=1e-9)


def test_unknown_log_name_is_a_clear_error():
    import walker

    with pytest.raises(ValueError) as e:
        walker.build_walker(log=["muscles.forces"])
    msg = str(e.value)
    assert "'muscles.forces'" in msg and "muscles.force," in msg and "planner.desired_acceleration" in msg
    with pytest.raises(ValueError, match="'planner.jerk'"):
        walker.build_walker(log=[("planner", "jerk")])


def test_fixed_trunk_into_a_callers_builder_holds_gravity_at_rest():
    """Static check: the trunk welded, legs at q0, the muscles replaced by an external torque equal to
    the gravity torque (Drake's CalcGravityGeneralizedForces): the legs stay at rest (|q̈| tiny)."""
    from pydrake.systems.framework import DiagramBuilder

    import walker
    from walker.model.params import N_JOINTS, initial_joint_angles

    q0 = initial_joint_angles()
    builder = DiagramBuilder()
    fd = walker.build_fixed_trunk(walker.MovementSchedule([0.0], [0.5], [q0], np.ones(N_JOINTS)), builder=builder,
                                  external_torque=True, log=["plant.state"])
    assert fd.diagram is None and set(fd.inputs) == {"applied_spatial_force", "joint_torque"}
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    fd.initialize(ctx, q0)
    pc = fd.plant.GetMyMutableContextFromRoot(ctx)
    tau_g = fd.plant.CalcGravityGeneralizedForces(pc)  # generalized forces of gravity, plant's v order
    # cancel gravity, the muscles' and the limits' torques at this state: τ_ext = −τ_g(joints) − τ_muscle − τ_limit
    from walker.body.plant import joint_limit_torque

    jc = fd.layers["body"].GetMyMutableContextFromRoot(ctx)
    muscle = fd.core.torques.GetOutputPort("joint_torque").Eval(fd.core.torques.GetMyContextFromRoot(ctx))
    others = muscle + joint_limit_torque(*fd.body.get_joint_state(pc))
    fd.inputs["joint_torque"].FixValue(jc, -tau_g[fd.body.v_joint_index] - others)
    qdd = fd.plant.get_generalized_acceleration_output_port().Eval(pc)
    assert np.max(np.abs(qdd)) < 1e-9
    fd.inputs["joint_torque"].FixValue(jc, -others)  # without the compensation the legs fall
    assert np.max(np.abs(fd.plant.get_generalized_acceleration_output_port().Eval(pc))) > 1.0


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S)
    assert m, "README: a ```python block under '## Python API'"
    return m.group(1)


def test_readme_example_runs(tmp_path, monkeypatch):
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 14
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own example
    png = list(tmp_path.glob("*.png"))
    assert png, "the example saves its figure"
    force = ns["force"]
    i = ns["walker"].MUSCLE_NAMES.index("left_SOL")
    assert force.data().shape[0] == 22 and force.num_samples() > 100
    assert np.all(np.isfinite(force.data())) and force.data()[i].max() > 100.0  # the stance soleus carries the body


def test_fused_walker_in_a_callers_builder_walks_as_its_own_diagram():
    """The fused controller added into a caller's builder (the push input left free) gives the same
    0.1 s as the diagram it builds itself."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    import walker

    scn = walker.walk_scenario("drake", duration_s=0.1)
    runs = []
    for builder in (None, DiagramBuilder()):
        fw = walker.build_fused_walker(builder=builder, **walker.build_options(scn))
        assert set(fw.inputs) == {"applied_spatial_force"} and (fw.diagram is None) == (builder is not None)
        sim = Simulator(fw.diagram if builder is None else builder.Build())
        fw.initialize(sim.get_mutable_context(), **walker.initial_options(scn))
        sim.AdvanceTo(scn.duration_s)
        runs.append(fw.loggers["plant_state"].FindLog(sim.get_context()).data())
    np.testing.assert_array_equal(runs[0], runs[1])
