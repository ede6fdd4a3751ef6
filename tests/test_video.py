"""Video export: the ray-traced bodies, the overlays, the .mp4 and .gif files.

Two one-box agents stand in for a playback (agent 1 slides 0.6 m sideways over the clip) beside a
two-person T-pose clip; files are decoded again by ffmpeg (imageio-ffmpeg's reader) and by Pillow,
and the pixels are compared to where the camera's own projection puts the boxes.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from buddy_warp.clip import InteractionClip
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.errors import BuddyError
from buddy_warp.export.playback import Playback
from buddy_warp.export.trajectory import GEO_BOX, AgentTrajectory
from buddy_warp.skeleton import JOINT_INDEX, NUM_JOINTS, forward_kinematics

pytest.importorskip("newton")
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
from PIL import Image  # noqa: E402

from buddy_warp.export.video import GIF_FPS, VideoRenderer, filmstrip, follow_camera, write_mp4, write_video  # noqa: E402

FRAMES = 6
FPS = 30.0
W, H = 96, 64
BOX_HALF = 0.25
SLIDE = 0.6  # metres agent 1 moves along x over the clip


def t_pose_clip() -> InteractionClip:
    rot = np.broadcast_to(np.eye(3), (FRAMES, 2, NUM_JOINTS, 3, 3)).copy()
    root = np.zeros((FRAMES, 2, 3))
    root[:, :, 2] = 0.95
    root[:, 1, 0] = 1.2
    return InteractionClip(forward_kinematics(rot, root).astype(np.float32), FPS, "test_scene")


def box_agent(name: str, x: np.ndarray) -> AgentTrajectory:
    """One body with one box at height 0.5, at x [T]."""
    q = np.zeros((FRAMES, 1, 7), dtype=np.float32)
    q[:, 0, 0], q[:, 0, 2], q[:, 0, 6] = x, 0.5, 1.0
    return AgentTrajectory(
        name=name, embodiment="box", body_names=("base",), body_q=q, shape_body=np.array([0]),
        shape_type=np.array([GEO_BOX]), shape_scale=np.full((1, 3), BOX_HALF, dtype=np.float32),
        shape_transform=np.array([[0, 0, 0, 0, 0, 0, 1]], dtype=np.float32),
    )  # fmt: skip


@pytest.fixture(scope="module")
def scene() -> tuple[EmbeddedGraph, Playback]:
    clip = t_pose_clip()
    edges = np.zeros((FRAMES, 2, 2), dtype=np.int32)
    edges[:, 1] = (JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"])
    graph = EmbeddedGraph.from_edges(clip, edges)
    agents = [box_agent("agent0_box", np.zeros(FRAMES)), box_agent("agent1_box", 1.2 + np.linspace(0, SLIDE, FRAMES))]
    r_ic = np.linspace(0.2, 0.8, FRAMES)
    r_ic[0] = np.nan
    return graph, Playback(agents, None, {"r_ic": r_ic}, "test boxes")


@pytest.fixture(scope="module")
def renderer(scene) -> VideoRenderer:
    return VideoRenderer(*scene, width=W, height=H)


def box_pixel(renderer: VideoRenderer, agent: int, t: int) -> tuple[int, int]:
    """Column and row at which the camera's projection puts agent ``agent``'s box centre at frame ``t``."""
    centre = renderer.playback.agents[agent].body_q[t, 0, :3]
    (x, y), front = renderer.camera.project(centre, t)
    assert front
    return int(x), int(y)


def test_the_camera_keeps_a_pair_walking_apart_in_frame():
    """Two points leaving each other 4 m along y and drifting 3 m along x stay inside the image at
    every frame, and the camera looks across the line between them (their image x differ)."""
    T = 90
    s = np.linspace(0.0, 1.0, T)[:, None]
    a = np.concatenate([3 * s, -2 * s, np.full_like(s, 1.0)], axis=1)
    b = np.concatenate([3 * s, 0.5 + 2 * s, np.full_like(s, 0.2)], axis=1)
    points = np.stack([a, b], axis=1)  # [T, 2, 3]
    camera = follow_camera(points, points[0], 30.0, 320, 180)
    for t in range(T):
        px, front = camera.project(points[t], t)
        assert front.all() and (px >= 0).all() and (px[:, 0] <= 320).all() and (px[:, 1] <= 180).all()
    px, _ = camera.project(points[0], 0)
    assert abs(px[0, 0] - px[1, 0]) > 20


def test_bodies_are_drawn_where_the_camera_projects_them(renderer):
    """Boxes moved 50 m under the floor leave floor and sky; the pixels that change are those the
    camera's pinhole projection (independent of the ray tracer) puts the boxes at."""
    with_boxes = renderer.bodies(0).astype(int)
    saved = renderer.body_q.copy()
    try:
        renderer.body_q[..., 2] -= 50.0
        empty = renderer.bodies(0).astype(int)
    finally:
        renderer.body_q[:] = saved
    changed = np.abs(with_boxes - empty).sum(axis=-1) > 30
    for agent in range(2):
        x, y = box_pixel(renderer, agent, 0)
        assert changed[y - 1 : y + 2, x - 1 : x + 2].all(), f"agent {agent} not drawn at its projection"
    assert 0.02 < changed.mean() < 0.6
    assert with_boxes.std() > 10  # shaded, not flat


def test_a_body_that_moves_changes_its_pixels_and_one_that_stays_does_not(renderer):
    fixed = replace(renderer.camera, eye=np.repeat(renderer.camera.eye[:1], FRAMES, axis=0))
    moving = renderer.camera
    renderer.camera = fixed
    try:
        first, last = renderer.bodies(0).astype(int), renderer.bodies(FRAMES - 1).astype(int)
        x0, y0 = box_pixel(renderer, 0, 0)
        was = box_pixel(renderer, 1, 0)
        now = box_pixel(renderer, 1, FRAMES - 1)
    finally:
        renderer.camera = moving
    assert np.abs(first[y0, x0] - last[y0, x0]).sum() <= 3  # agent 0 stands still
    for x, y in (was, now):  # agent 1 slid further than its box is wide: both places change
        assert np.abs(first[y, x] - last[y, x]).sum() > 30


def test_overlays_draw_the_ghost_and_the_changing_text(renderer):
    bodies, frame0, frame5 = renderer.bodies(0), renderer.frame(0), renderer.frame(FRAMES - 1)
    assert frame0.shape == (H, W, 3) and frame0.dtype == np.uint8
    ghost = np.abs(frame0.astype(int) - bodies.astype(int)).sum(axis=-1) > 20
    assert ghost.mean() > 0.05
    corner = (slice(0, H // 3), slice(0, W // 2))  # the text box: the time and r_ic differ
    assert np.abs(frame0[corner].astype(int) - frame5[corner].astype(int)).max() > 50


def test_mp4_decodes_to_one_frame_per_clip_frame_at_the_size_asked(tmp_path, scene, renderer):
    path = write_video(tmp_path / "out" / "clip.mp4", *scene, width=W, height=H)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(H, W, 3) for f in reader]
    assert tuple(meta["size"]) == (W, H) and meta["fps"] == pytest.approx(FPS)
    assert len(frames) == FRAMES
    assert np.abs(frames[2].astype(float) - renderer.frame(2).astype(float)).mean() < 6  # lossy, close
    assert [p.name for p in path.parent.iterdir()] == ["clip.mp4"]  # no temporary file left


def test_gif_loops_at_the_gif_frame_rate(tmp_path, scene, renderer):
    path = write_video(tmp_path / "clip.gif", *scene, width=W, height=H)
    with Image.open(path) as gif:
        expected = int((FRAMES - 1) / FPS * GIF_FPS) + 1
        assert gif.n_frames == expected and gif.size == (W, H)
        assert gif.info["duration"] == 1000 / GIF_FPS and gif.info["loop"] == 0
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(float)
    assert np.abs(first - renderer.frame(0).astype(float)).mean() < 8


def test_a_video_path_with_another_suffix_is_one_clear_error(tmp_path, scene, capsys):
    with pytest.raises(BuddyError, match=r"\.mp4 or \.gif"):
        write_video(tmp_path / "clip.avi", *scene, width=W, height=H)
    with pytest.raises(BuddyError, match="even"):
        VideoRenderer(*scene, width=W + 1, height=H)

    from train.export import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--scene", "circling", "--kinematic", "--video", str(tmp_path / "clip.avi"), "--no-progress"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --video {tmp_path / 'clip.avi'}: expected a file ending in .mp4 or .gif"]
    assert not list(Path(tmp_path).iterdir())


def test_a_filmstrip_holds_evenly_spaced_frames_first_and_last_side_by_side(tmp_path):
    grey = [20 * k for k in range(11)]  # frame k is a flat grey of level 20 k
    video = tmp_path / "grey.mp4"
    write_mp4(video, (np.full((32, 64, 3), g, dtype=np.uint8) for g in grey), FPS)
    still = filmstrip(video, tmp_path / "docs" / "strip.png", count=3, width=32)
    with Image.open(still) as image:
        assert image.size == (3 * 32, 16)
        tiles = np.asarray(image.convert("RGB")).astype(float).reshape(16, 3, 32, 3)
    levels = tiles.mean(axis=(0, 2, 3))
    np.testing.assert_allclose(levels, [grey[0], grey[5], grey[10]], atol=4)  # H.264 is lossy
    assert [p.name for p in still.parent.iterdir()] == ["strip.png"]


def test_a_filmstrip_of_a_file_that_is_no_video_is_one_clear_error(tmp_path):
    bad = tmp_path / "video.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(BuddyError, match=f"{bad}: not a readable video"):
        filmstrip(bad, tmp_path / "strip.png")
    assert not (tmp_path / "strip.png").exists()
