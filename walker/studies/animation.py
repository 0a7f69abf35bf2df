"""Meshcat replays written as self-contained HTML files, and screenshots of them.

:func:`write_replay` rebuilds the body (visual geometry of ``sdf/walker.sdf``) in a
visualisation-only diagram, poses it at every frame of a logged trajectory, records
the frames into a Meshcat animation and saves ``meshcat.StaticHtml()`` — a file that
opens in any browser without a running server. The scene a person can watch:

* **the ground** is drawn along the whole path (a slab under the walked area with 1-m
  transverse bands, darker every 5 m, and longitudinal lines every 0.5 m, so that forward and
  sideways motion are visible), Meshcat's own 10-m grid and axes are hidden; obstacles, if
  the scene has any, are drawn as boxes;
* **a camera that follows**: for a floating trunk the recording also animates the transform
  of the scene's root ``/drake`` by minus the trunk's horizontal position (smoothed over
  :data:`FOLLOW_WINDOW_S`), so the walker stays in the middle of the view while the ground
  slides under it — the same picture as a camera moving with the walker, but the orbit
  controls keep turning about the walker (animating ``/Cameras/default`` itself moves the
  camera without its orbit target, which three.js keeps in world coordinates). The camera
  looks from the front right at :data:`CAMERA_OFFSET_M` with a :data:`CAMERA_FOV_DEG` field of
  view, so the 1.8-m body fills about two thirds of the frame height.

:func:`screenshot` renders a replay at chosen times in headless Chromium (``walker
replay-shot RUN_DIR``): it writes a copy of the HTML with a script that pauses the
animation and seeks to the time, then runs ``chromium --headless --screenshot``.
"""
from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from ..body.plant import add_body, model_to_world

#: the follow camera tracks the trunk's horizontal position averaged over this window [s]
#: (the trunk sways ±3 cm sideways and surges within each step; the camera should not)
FOLLOW_WINDOW_S = 1.0
#: camera position relative to the followed point on the ground below the trunk, and its target
#: (Drake world: x forward, y left, z up) [m]
CAMERA_OFFSET_M = (1.9, -3.0, 1.35)
CAMERA_TARGET_M = (0.0, 0.0, 0.92)
#: vertical field of view of the replay camera [deg] (Meshcat's default 75° makes the body small)
CAMERA_FOV_DEG = 45.0
#: the drawn ground extends this far beyond the path on every side [m]
GROUND_MARGIN_M = 10.0

_GROUND = Rgba(0.80, 0.80, 0.76, 1.0)
_BAND = Rgba(0.68, 0.68, 0.64, 1.0)
_BAND_5M = Rgba(0.40, 0.40, 0.38, 1.0)
_LINE = Rgba(0.55, 0.55, 0.52, 1.0)
_OBSTACLE = Rgba(0.85, 0.35, 0.15, 0.9)


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``x`` (k, d) over ``n`` samples. The ends are padded by point
    reflection (``2 x_0 − x_j``), which keeps a linear trend: a walker at constant speed is followed
    without lag up to the last frame."""
    x = np.asarray(x, float)
    h = min(n // 2, len(x) - 1)
    if h < 1:
        return x.copy()
    pad = np.vstack([2 * x[0] - x[h:0:-1], x, 2 * x[-1] - x[-2 : -h - 2 : -1]])
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), pad]), axis=0)
    return (c[2 * h + 1 :] - c[: -2 * h - 1]) / (2 * h + 1)


def _forward_fill(x: np.ndarray) -> np.ndarray:
    """Rows with a non-finite entry (a run that diverged as it fell) replaced by the last finite row."""
    x = np.array(x, float)
    ok = np.all(np.isfinite(x), axis=1)
    if ok.all() or not ok.any():
        return np.nan_to_num(x)
    last = np.maximum.accumulate(np.where(ok, np.arange(len(x)), -1))
    x[~ok] = x[np.where(last < 0, np.argmax(ok), last)[~ok]]
    return x


def draw_ground(meshcat: Meshcat, x_range, y_range, path: str = "/drake/ground") -> int:
    """Ground under the box ``x_range`` × ``y_range`` (Drake world, m; surface at z = 0): a slab, a
    transverse band every other metre (a dark one every 5 m) and longitudinal lines every 0.5 m.
    Returns the number of objects drawn."""
    x0, x1 = float(np.floor(x_range[0])), float(np.ceil(x_range[1]))
    y0, y1 = float(np.floor(y_range[0])), float(np.ceil(y_range[1]))
    lx, ly = x1 - x0, y1 - y0
    meshcat.SetObject(f"{path}/slab", Box(lx, ly, 0.1), _GROUND)
    meshcat.SetTransform(f"{path}/slab", RigidTransform([0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.05]))
    n = 1
    # bands lie 1 mm proud of the slab and lines 2 mm (no z-fighting)
    for k, x in enumerate(np.arange(x0, x1)):
        if int(x) % 5 == 0:
            meshcat.SetObject(f"{path}/band{k}", Box(0.08, ly, 0.01), _BAND_5M)
            meshcat.SetTransform(f"{path}/band{k}", RigidTransform([x, 0.5 * (y0 + y1), -0.003]))
        elif int(x) % 2 == 1:
            meshcat.SetObject(f"{path}/band{k}", Box(1.0, ly, 0.01), _BAND)
            meshcat.SetTransform(f"{path}/band{k}", RigidTransform([x + 0.5, 0.5 * (y0 + y1), -0.004]))
        else:
            continue
        n += 1
    for k, y in enumerate(np.arange(y0, y1 + 1e-9, 0.5)):
        meshcat.SetObject(f"{path}/line{k}", Box(lx, 0.015, 0.01), _LINE)
        meshcat.SetTransform(f"{path}/line{k}", RigidTransform([0.5 * (x0 + x1), y, -0.003]))
        n += 1
    return n


def draw_obstacles(meshcat: Meshcat, obstacles, path: str = "/drake/obstacles") -> int:
    """Boxes ``[{"center_m": [x, y, z], "size_m": [sx, sy, sz]}, ...]`` in model axes (x forward,
    y up, z right; sizes along those axes) drawn in the Drake world. Returns the number drawn."""
    for k, ob in enumerate(obstacles):
        c = model_to_world(np.asarray(ob["center_m"], float))
        s = np.abs(model_to_world(np.asarray(ob["size_m"], float)))
        meshcat.SetObject(f"{path}/box{k}", Box(*s), _OBSTACLE)
        meshcat.SetTransform(f"{path}/box{k}", RigidTransform(c))
    return len(obstacles)


def write_replay(path, t, q8, *, fixed_trunk: bool = True, trunk_position=(0.0, 1.5, 0.0), trunk_poses=None, fps: float = 50.0,
                 obstacles=()):
    """Write an HTML replay of joint trajectories ``q8`` (n, 8) sampled at ``t`` (n,).

    ``trunk_poses``: optional (n, 7) Drake free-body positions [quaternion wxyz, xyz]
    of the trunk for a floating body; otherwise the trunk is welded at
    ``trunk_position`` (model axes, m). ``obstacles``: boxes for :func:`draw_obstacles`.
    A floating trunk is followed by the camera (module docstring); a welded one is seen from the
    front right, looking at its legs.
    """
    t = np.asarray(t, float)
    q8 = np.asarray(q8, float)
    builder = DiagramBuilder()
    # the plant's own ground is a 20-m visual; the replay draws its ground along the path instead
    body = add_body(builder, time_step=0.0, fixed_trunk=fixed_trunk, trunk_position_model=trunk_position, ground=False)
    meshcat = Meshcat()
    vis = MeshcatVisualizer.AddToBuilder(builder, body.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = body.plant.GetMyMutableContextFromRoot(ctx)
    iq = body.trunk.floating_positions_start() if trunk_poses is not None else 0
    frames = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, frames), 0, len(t) - 1)

    # the followed point: the trunk's horizontal position, smoothed (Drake world x, y)
    if trunk_poses is not None:
        xy = _forward_fill(np.asarray(trunk_poses, float)[:, 4:6])
    else:
        xy = np.tile(model_to_world(np.asarray(trunk_position, float))[:2], (len(t), 1))
    span = [xy.min(axis=0), xy.max(axis=0)]
    for ob in obstacles:
        c = model_to_world(np.asarray(ob["center_m"], float))[:2]
        span = [np.minimum(span[0], c), np.maximum(span[1], c)]
    draw_ground(meshcat, (span[0][0] - GROUND_MARGIN_M, span[1][0] + GROUND_MARGIN_M),
                (span[0][1] - GROUND_MARGIN_M, span[1][1] + GROUND_MARGIN_M))
    draw_obstacles(meshcat, obstacles)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    following = trunk_poses is not None
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    centre = _moving_average(xy, max(int(round(FOLLOW_WINDOW_S / dt)), 1))

    vis.StartRecording(set_transforms_while_recording=False)
    rec = vis.get_mutable_recording()
    for k, i in zip(frames, idx):
        ctx.SetTime(float(k))
        if trunk_poses is not None:
            q = body.plant.GetPositions(pc)
            q[iq : iq + 7] = trunk_poses[i]
            body.plant.SetPositions(pc, q)
        body.set_joint_state(pc, q8[i], np.zeros(8))
        diagram.ForcedPublish(ctx)
        if following:
            rec.SetTransform(rec.frame(float(k)), "/drake", RigidTransform([-centre[i, 0], -centre[i, 1], 0.0]))
    vis.StopRecording()
    vis.PublishRecording()
    meshcat.SetCamera(Meshcat.PerspectiveCamera(fov=CAMERA_FOV_DEG))
    if following:
        meshcat.SetTransform("/drake", RigidTransform([-centre[0, 0], -centre[0, 1], 0.0]))
        target = np.array(CAMERA_TARGET_M)
        meshcat.SetCameraPose(np.array(CAMERA_OFFSET_M), target)
    else:
        # the welded trunk's legs hang between ~0.15 m and its height: look at the legs
        x_t, y_t, z_t = (float(v) for v in model_to_world(np.asarray(trunk_position, float)))
        meshcat.SetCameraPose(np.array([x_t + 1.2, y_t - 2.4, z_t - 0.2]), np.array([x_t, y_t, z_t - 0.6]))
    html = meshcat.StaticHtml()
    Path(path).write_text(html)
    return Path(path)


# ------------------------------------------------------------------------ screenshots
_SEEK_SCRIPT = """
<script>
// walker.studies.animation.screenshot: pause the recording at t = %(t).6f s once it is loaded
(function seekWhenLoaded(tries) {
  if (typeof viewer !== "undefined" && viewer.animator && viewer.animator.actions.length > 0) {
    viewer.animator.pause();
    viewer.animator.seek(%(t).6f);
    if (viewer.gui) { viewer.gui.hide(); }
    viewer.set_dirty();
    return;
  }
  if (tries > 0) { setTimeout(function () { seekWhenLoaded(tries - 1); }, 50); }
})(400);
</script>
</body>"""


def find_chromium() -> str:
    """Path of a Chromium executable (``chromium``, ``chromium-browser``, ``google-chrome``)."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    raise FileNotFoundError("no chromium found on PATH: install it (e.g. apt-get install chromium) to take replay screenshots")


def screenshot(html_path, png_path, time_s: float, *, size=(1280, 720), budget_ms: int = 20000, chromium: str | None = None,
               timeout_s: float = 300.0) -> Path:
    """Render the replay ``html_path`` at ``time_s`` [s] (clamped to the recording) into ``png_path``
    with headless Chromium (software WebGL). Returns the PNG path; raises ``RuntimeError`` if
    Chromium writes no image."""
    html = Path(html_path).read_text()
    if "</body>" not in html:
        raise ValueError(f"{html_path}: not a Meshcat static HTML replay (no </body>)")
    seek = _SEEK_SCRIPT % {"t": float(time_s)}
    png_path = Path(png_path).resolve()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "shot.html"
        i = html.rindex("</body>")
        page.write_text(html[:i] + seek + html[i + len("</body>"):])
        cmd = [chromium or find_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
               "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio",
               f"--user-data-dir={tmp}/profile", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={int(budget_ms)}", f"--screenshot={png_path}", page.as_uri()]
        if png_path.exists():
            png_path.unlink()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    if not png_path.exists():
        raise RuntimeError(f"chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-2000:]}")
    return png_path
