"""Meshcat replays a person can watch: the ground along the whole path, a camera that follows,
obstacles; screenshots in headless Chromium (when installed)."""
import base64
import re
import shutil

import numpy as np
import pytest

from walker.body.plant import trunk_pose_in_world
from walker.studies import animation as A

msgpack = pytest.importorskip("msgpack")  # in the test extras (pyproject.toml)


def _commands(html: str) -> list:
    """The Meshcat commands embedded in a StaticHtml file (base64 msgpack blobs)."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [msgpack.unpackb(base64.b64decode(b), raw=False, strict_map_key=False) for b in blobs]


def _walk_poses(t, speed=1.25, sway=0.03, drift=0.05):
    """Trunk free-body positions [wxyz, xyz] (Drake world) of a trunk walking at ``speed`` along x,
    swaying ±``sway`` sideways once per stride (1 s) and drifting ``drift`` m/s to the left."""
    X = trunk_pose_in_world((0.0, 1.3, 0.0))
    wxyz = X.rotation().ToQuaternion().wxyz()
    p = np.column_stack([speed * t, drift * t + sway * np.sin(2 * np.pi * t), np.full_like(t, X.translation()[2])])
    return np.column_stack([np.tile(wxyz, (len(t), 1)), p])


@pytest.fixture(scope="module")
def walk_replay(tmp_path_factory):
    t = np.arange(0.0, 8.0 + 1e-9, 0.01)
    q = np.tile([np.pi, 0.0, np.pi, np.pi / 2] * 2, (len(t), 1))
    poses = _walk_poses(t)
    obstacle = {"center_m": [5.0, 0.1, 0.0], "size_m": [0.2, 0.2, 0.6]}  # model axes: 20 cm high, 60 cm wide
    path = A.write_replay(tmp_path_factory.mktemp("replay") / "replay.html", t, q, fixed_trunk=False, trunk_poses=poses,
                          fps=25.0, obstacles=[obstacle])
    return t, poses, path, _commands(path.read_text())


def test_ground_covers_the_whole_path_with_stripes(walk_replay):
    t, poses, _, cmds = walk_replay
    objs = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    tf = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    g = objs["/drake/ground/slab"]["object"]["geometries"][0]
    centre = tf["/drake/ground/slab"][:3, 3]
    x_lo, x_hi = centre[0] - g["width"] / 2, centre[0] + g["width"] / 2
    y_lo, y_hi = centre[1] - g["height"] / 2, centre[1] + g["height"] / 2
    # the 10-m walk (plus margin) lies on the slab, not only Meshcat's 10-m grid
    assert x_lo <= poses[:, 4].min() - A.GROUND_MARGIN_M + 1 and x_hi >= poses[:, 4].max() + A.GROUND_MARGIN_M - 1
    assert y_lo <= poses[:, 5].min() - A.GROUND_MARGIN_M + 1 and y_hi >= poses[:, 5].max() + A.GROUND_MARGIN_M - 1
    assert centre[2] + g["depth"] / 2 == pytest.approx(0.0)  # surface at the contact ground's z = 0
    # transverse bands every other metre and a dark mark every 5 m: about half a band per metre
    bands = [p for p in objs if p.startswith("/drake/ground/band")]
    assert 0.4 * g["width"] <= len(bands) <= 0.7 * g["width"]
    hidden = {c["path"] for c in cmds if c["type"] == "set_property" and c["property"] == "visible" and c["value"] is False}
    assert {"/Grid", "/Axes"} <= hidden


def test_the_camera_follows_the_walker(walk_replay):
    """The recording moves the scene root /drake by minus the (smoothed) trunk position: the trunk stays
    within a few centimetres of the view's centre at the start, the middle and the end of the walk."""
    t, poses, _, cmds = walk_replay
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    (root,) = [a for a in anim["animations"] if a["path"] == "/drake"]
    fps = root["clip"]["fps"]
    (track,) = [tr for tr in root["clip"]["tracks"] if tr["name"] == ".position"]
    times = np.array([k["time"] for k in track["keys"]]) / fps
    shift = np.array([k["value"] for k in track["keys"]])
    assert times[-1] == pytest.approx(t[-1], abs=0.05) and len(times) > 100
    for when in (0.0, 4.0, t[-1]):
        k = int(np.argmin(np.abs(times - when)))
        i = int(np.argmin(np.abs(t - times[k])))
        in_view = poses[i, 4:6] + shift[k, :2]
        assert np.all(np.abs(in_view) < 0.05), (when, in_view)  # sway ±3 cm is not followed
        assert shift[k, 2] == 0.0  # the camera does not bob with the trunk
    # the camera looks at the walker from the front right, close enough for the body to fill the frame
    (cam,) = [c for c in cmds if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>"]
    assert 2.5 < np.linalg.norm(cam["value"]) < 5.0


def test_obstacles_are_drawn_where_the_scene_has_them(walk_replay):
    _, _, _, cmds = walk_replay
    objs = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    tf = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in cmds if c["type"] == "set_transform"}
    g = objs["/drake/obstacles/box0"]["object"]["geometries"][0]
    # model (x fwd, y up, z right) -> Drake world (x fwd, y left, z up)
    assert (g["width"], g["height"], g["depth"]) == pytest.approx((0.2, 0.6, 0.2))
    np.testing.assert_allclose(tf["/drake/obstacles/box0"][:3, 3], [5.0, 0.0, 0.1], atol=1e-12)


def test_moving_average_follows_a_constant_speed_without_lag():
    t = np.arange(0, 5, 0.01)[:, None]
    x = np.hstack([1.3 * t + 2.0, -0.2 * t])
    np.testing.assert_allclose(A._moving_average(x, 101), x, atol=1e-12)
    wobble = np.hstack([np.sin(2 * np.pi * t), np.zeros_like(t)])  # one period per window averages out
    assert np.abs(A._moving_average(wobble, 101)[100:-100, 0]).max() < 0.02


@pytest.mark.slow
@pytest.mark.skipif(not any(shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")),
                    reason="no chromium on PATH (apt-get install chromium)")
def test_screenshot_shows_the_walker_at_the_end_of_the_walk(walk_replay, tmp_path):
    """Headless Chromium at the last frame: the blue trunk (0.6 m of the 1.8-m body) is in the frame and
    large (not a speck far away, not off screen), near the centre."""
    from PIL import Image

    _, _, path, _ = walk_replay
    png = A.screenshot(path, tmp_path / "end.png", 1e9, size=(480, 270))
    im = np.asarray(Image.open(png).convert("RGB")).astype(int)
    blue = (im[..., 2] > 150) & (im[..., 2] - im[..., 0] > 80) & (im[..., 2] - im[..., 1] > 40)
    rows, cols = np.flatnonzero(blue.any(axis=1)), np.flatnonzero(blue.any(axis=0))
    assert len(rows) > 0.2 * im.shape[0], len(rows)  # the trunk alone spans a fifth of the frame height or more
    assert 0.3 * im.shape[1] < cols.mean() < 0.7 * im.shape[1] and 0.1 * im.shape[0] < rows.mean() < 0.6 * im.shape[0]


def test_replay_shot_rejects_bad_input_clearly(tmp_path, capsys, walk_replay):
    from walker.cli import main

    assert main(["replay-shot", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    _, _, path, _ = walk_replay
    assert main(["replay-shot", str(path), "--size", "1280"]) == 2
    assert "--size '1280' must be WIDTHxHEIGHT, each 64..4096 pixels" in capsys.readouterr().err
    assert main(["replay-shot", str(path), "--at", "middle"]) == 2
    assert "--at 'middle' must be 'start', 'end' or a time in seconds" in capsys.readouterr().err
