"""Meshcat replays written as self-contained HTML files.

:func:`write_replay` rebuilds the body (visual geometry of ``sdf/walker.sdf``) in a
visualisation-only diagram, poses it at every frame of a logged trajectory, records
the frames into a Meshcat animation and saves ``meshcat.StaticHtml()`` — a file that
opens in any browser without a running server.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.framework import DiagramBuilder

from ..body.plant import add_body


def write_replay(path, t, q8, *, fixed_trunk: bool = True, trunk_position=(0.0, 1.5, 0.0), trunk_poses=None, fps: float = 50.0):
    """Write an HTML replay of joint trajectories ``q8`` (n, 8) sampled at ``t`` (n,).

    ``trunk_poses``: optional (n, 7) Drake free-body positions [quaternion wxyz, xyz]
    of the trunk for a floating body; otherwise the trunk is welded at
    ``trunk_position`` (model axes, m).
    """
    t = np.asarray(t, float)
    q8 = np.asarray(q8, float)
    builder = DiagramBuilder()
    body = add_body(builder, time_step=0.0, fixed_trunk=fixed_trunk, trunk_position_model=trunk_position, ground=True)
    meshcat = Meshcat()
    vis = MeshcatVisualizer.AddToBuilder(builder, body.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = body.plant.GetMyMutableContextFromRoot(ctx)
    iq = body.trunk.floating_positions_start() if trunk_poses is not None else 0
    vis.StartRecording(set_transforms_while_recording=False)
    frames = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, frames), 0, len(t) - 1)
    for k, i in zip(frames, idx):
        ctx.SetTime(float(k))
        if trunk_poses is not None:
            q = body.plant.GetPositions(pc)
            q[iq : iq + 7] = trunk_poses[i]
            body.plant.SetPositions(pc, q)
        body.set_joint_state(pc, q8[i], np.zeros(8))
        diagram.ForcedPublish(ctx)
    vis.StopRecording()
    vis.PublishRecording()
    # a side view that keeps the whole path in frame (Drake world: x forward, y left, z up)
    if trunk_poses is not None:
        x0, x1 = float(trunk_poses[0, 4]), float(trunk_poses[-1, 4])
        y_mid = 0.5 * float(trunk_poses[0, 5] + trunk_poses[-1, 5])
    else:
        x0 = x1 = 0.0
        y_mid = 0.0
    xm = 0.5 * (x0 + x1)
    dist = max(3.5, 0.7 * abs(x1 - x0))
    meshcat.SetCameraPose(np.array([xm + 0.3 * dist, y_mid - dist, 1.6]), np.array([xm, y_mid, 0.9]))
    html = meshcat.StaticHtml()
    Path(path).write_text(html)
    return Path(path)
