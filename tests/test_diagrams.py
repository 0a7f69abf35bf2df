"""The walking diagram is composed of one sub-diagram per layer (MODEL_SPEC §1.2), the commands
flowing down the floors sensors → supraspinal → spinal → muscles → body and only feedback
(the body's state and the muscles' afferent signals) going back up."""
import numpy as np
from pydrake.systems.framework import Diagram

from walker.diagrams import LAYERS, build_walker

#: signals that may go up the floors: the body's state and the muscles' own (proprioceptive,
#: and the moment arms the internal model needs)
FEEDBACK = {"plant_state", "joint_state", "joint_acceleration", "moment_arms", "force", "force_length", "force_velocity",
            "fiber_length", "fiber_velocity"}


def _connections(diagram):
    return {(src.get_name(), src.get_output_port(i).get_name(), dst.get_name(), dst.get_input_port(j).get_name())
            for (dst, j), (src, i) in diagram.connection_map().items()}


def test_walker_layers_hold_their_blocks_and_the_handles_reach_them():
    wd = build_walker(push=True)
    layers = {s.get_name(): s for s in wd.diagram.GetSystems() if isinstance(s, Diagram)}
    assert tuple(layers) == LAYERS and wd.layers.keys() == layers.keys()
    inside = {name: {s.get_name() for s in d.GetSystems()} for name, d in layers.items()}
    for layer, blocks in {
        "sensors": ("state_estimate", "contact_sensor", "vestibular"),
        "supraspinal": ("gait_state_machine", "balance_control", "planner", "inverse_dynamics", "force_distribution",
                        "inverse_muscle_model"),
        "spinal": ("stretch_reflex", "stance_reflexes_left", "stance_reflexes_right", "leg_selector"),
        "muscles": ("musculoskeletal_geometry", "muscles", "muscle_torques"),
        "body": ("plant", "scene_graph", "joint_limits", "push"),
    }.items():
        assert set(blocks) <= inside[layer], (layer, inside[layer])
    # the dataclass handles are the leaf blocks inside the layers
    for layer, handle in (("sensors", wd.core.estimate), ("supraspinal", wd.fsm), ("supraspinal", wd.balance),
                          ("supraspinal", wd.core.inv_dyn), ("spinal", wd.core.reflex), ("muscles", wd.core.muscles),
                          ("body", wd.plant), ("body", wd.push)):
        assert layers[layer].GetSubsystemByName(handle.get_name()) is handle
    ctx = wd.diagram.CreateDefaultContext()
    wd.initialize(ctx)
    u_layer = layers["supraspinal"].GetOutputPort("descending_command").Eval(layers["supraspinal"].GetMyContextFromRoot(ctx))
    u_leaf = wd.core.inv_mus.GetOutputPort("descending_command").Eval(wd.core.inv_mus.GetMyContextFromRoot(ctx))
    assert np.array_equal(u_layer, u_leaf) and np.all(np.isfinite(u_leaf))


def test_commands_flow_down_the_floors_and_only_feedback_goes_up():
    wd = build_walker()
    floor = {name: k for k, name in enumerate(LAYERS)}
    links = [c for c in _connections(wd.diagram) if c[0] in floor and c[2] in floor]
    up = {(s, port, d) for s, port, d, _ in links if floor[s] > floor[d]}
    assert up and {port for _, port, _ in up} <= FEEDBACK, up
    down = {(s, port, d) for s, port, d, _ in links if floor[s] < floor[d]}
    # the efferent path, one floor at a time
    assert {("supraspinal", "descending_command", "spinal"), ("spinal", "stimulation", "muscles"),
            ("muscles", "joint_torque", "body")} <= down
    # the muscles are driven by the spinal layer only, the body by the muscles only
    assert {s for s, _, d, p in links if d == "muscles" and p == "stimulation"} == {"spinal"}
    assert {s for s, _, d, _ in links if d == "body"} == {"muscles"}
