"""The foot_friction option (walker.body.plant.ground_proximity_properties): a body option beyond the spec."""
import pytest
from pydrake.multibody.plant import CalcContactFrictionFromSurfaceProperties
from pydrake.systems.framework import DiagramBuilder

from walker.body.plant import add_body, ground_friction_for
from walker.model.scenario import ScenarioError, load_scenario
from walker.studies import walking as W


def _pair_friction(foot_friction):
    b = DiagramBuilder()
    body = add_body(b, time_step=1e-3, fixed_trunk=False, ground=True, foot_friction=foot_friction)
    insp = body.scene_graph.model_inspector()

    def mu(gid):
        return insp.GetProximityProperties(gid).GetProperty("material", "coulomb_friction")

    sphere = body.contact_geometries["left"][0]
    return CalcContactFrictionFromSurfaceProperties(mu(sphere), mu(body.ground_geometry))


@pytest.mark.parametrize("mu", [0.9, 1.2, 0.5])
def test_the_foot_ground_pair_gets_the_asked_coefficient(mu):
    """Drake combines 2 μ_f μ_g / (μ_f + μ_g); the ground's value is solved for so the pair has μ."""
    pair = _pair_friction(mu)
    assert pair.dynamic_friction() == pytest.approx(mu, rel=1e-12)
    assert pair.static_friction() >= pair.dynamic_friction()
    g = ground_friction_for(mu, 0.8)
    assert 2 * 0.8 * g / (0.8 + g) == pytest.approx(mu, rel=1e-14)


def test_as_built_friction_is_the_spec_pair_and_bad_values_are_refused():
    pair = _pair_friction(None)
    assert (pair.static_friction(), pair.dynamic_friction()) == pytest.approx((0.9, 0.8), rel=1e-12)
    with pytest.raises(ValueError, match="foot_friction"):
        ground_friction_for(1.7, 0.8)
    assert W.WalkScenario().foot_friction == 0.0
    with pytest.raises(ScenarioError, match="foot_friction"):
        load_scenario(W.WalkScenario, None, ["foot_friction=0.05"])
    with pytest.raises(ScenarioError, match="foot_friction"):
        load_scenario(W.WalkScenario, None, ["foot_friction=2.0"])


def test_both_controllers_build_the_body_with_the_option():
    from walker.diagrams import build_walker
    from walker.fused import build_fused_walker

    scn = load_scenario(W.WalkScenario, None, ["foot_friction=0.9"])
    opts = W.build_options(scn)
    assert opts["foot_friction"] == 0.9 and W.build_options(W.WalkScenario())["foot_friction"] is None
    for build in (build_walker, build_fused_walker):
        body = build(**opts).body
        insp = body.scene_graph.model_inspector()
        mu = [insp.GetProximityProperties(g).GetProperty("material", "coulomb_friction")
              for g in (body.contact_geometries["right"][2], body.ground_geometry)]
        assert CalcContactFrictionFromSurfaceProperties(*mu).dynamic_friction() == pytest.approx(0.9, rel=1e-12)
