"""The live viewer (``train.play``, ``buddy_warp.live``): episodes over the whole clip played into a
viewer with the demonstration's bones and the graph's edges, the page served by viser and rendered
by a real headless browser, Ctrl-C, and bad input as one line and exit 2.

The run is a stand-in: an untrained policy of the stretch pair on the first second of the circling
scene (the rendering and the wiring are under test, not what was learned).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from newton.viewer import ViewerNull

import scenes
from buddy_warp.clip import InteractionClip
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.export.colors import PERSON_COLORS
from buddy_warp.skeleton import NUM_JOINTS, PARENTS

REPO = Path(__file__).resolve().parents[1]
FRAMES = 30
AGENTS = ("stretch", "stretch")
CHROMIUM = Path("/usr/bin/chromium")
#: how long a started `train.play` may take to print its address (imports, env build, Warp's cache)
STARTUP_S = 240


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def can_listen(port: int) -> bool:
    """Whether a server could listen on ``port`` now (a closed connection's TIME_WAIT does not stop one)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


@pytest.fixture(scope="session")
def short_eig(tmp_path_factory) -> Path:
    """The circling scene's first second with the root edge and the two wrist pairs as its graph."""
    clip = scenes.generate("circling", 0)
    short = InteractionClip(clip.positions[:FRAMES], clip.fps, clip.scene, source="circling, first second")
    edges = np.zeros((FRAMES, 3, 2), dtype=np.int32)
    edges[:, 1], edges[:, 2] = (20, 21), (21, 20)  # l_wrist-r_wrist, r_wrist-l_wrist
    path = tmp_path_factory.mktemp("eig") / "eig.npz"
    EmbeddedGraph.from_edges(short, edges).save(path)
    return path


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, short_eig) -> Path:
    """A run folder holding an untrained policy of the stretch pair on the short clip."""
    import torch

    from buddy_warp.eig import load_eig
    from buddy_warp.pipeline import make_env, make_policy

    run = tmp_path_factory.mktemp("run")
    eig = load_eig(short_eig)
    eig.save(run / "eig.npz")
    env = make_env(AGENTS, eig, 1, "cpu", 0)
    torch.manual_seed(0)
    torch.save({"policy": make_policy(env, AGENTS).state_dict(), "iteration": 0}, run / "checkpoint.pt")
    (run / "run.json").write_text(json.dumps({"scene": "circling", "agents": list(AGENTS), "eig": "test graph"}))
    return run


class RecordingViewer(ViewerNull):
    """A viewer that keeps each frame's time and every line batch logged in it."""

    def __init__(self) -> None:
        super().__init__(num_frames=10**9)
        self.times: list[float] = []
        self.lines: list[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]] = []

    def begin_frame(self, time: float) -> None:
        super().begin_frame(time)
        self.times.append(time)
        self.lines.append({})

    def log_lines(self, name, starts, ends, colors, width=0.01, hidden=False) -> None:
        if starts is not None:  # the viewer's own overlays log None while switched off
            self.lines[-1][name] = (starts.numpy().copy(), ends.numpy().copy(), colors.numpy().copy())


def test_overlay_draws_every_bone_of_both_people_and_the_frames_edges_between_the_agents():
    from buddy_warp.live import overlay_lines

    rng = np.random.default_rng(0)
    frames = 4
    clip = InteractionClip(rng.normal(size=(frames, 2, NUM_JOINTS, 3)).astype(np.float32), 30.0, "circling")
    edges = np.zeros((frames, 2, 2), dtype=np.int32)
    edges[:, 1] = [(20, 21), (21, 20), (15, 15), (20, 21)]
    graph = EmbeddedGraph.from_edges(clip, edges)
    vertices = rng.normal(size=(2, NUM_JOINTS, 3)).astype(np.float32)
    lines = overlay_lines(graph, 2, vertices)
    assert set(lines) == {"demonstration/person0", "demonstration/person1", "graph/edges"}
    for p in range(2):
        starts, ends, colors = lines[f"demonstration/person{p}"]
        drawn = {(tuple(a), tuple(b)) for a, b in zip(starts, ends)}
        pos = clip.positions[2, p]
        bones = {(tuple(pos[PARENTS[j]]), tuple(pos[j])) for j in range(1, NUM_JOINTS)}
        assert drawn == bones
        np.testing.assert_allclose(colors, np.tile(PERSON_COLORS[p], (NUM_JOINTS - 1, 1)), atol=1e-6)
    starts, ends, _ = lines["graph/edges"]
    np.testing.assert_array_equal(starts, vertices[0, [0, 15]])  # pelvis, then head of agent 0
    np.testing.assert_array_equal(ends, vertices[1, [0, 15]])


def test_one_episode_plays_the_whole_clip_from_its_first_frame(tiny_run):
    from buddy_warp.live import play, policy_live
    from buddy_warp.pipeline import RunFolder

    env, controller, start = policy_live(RunFolder(tiny_run))
    viewer = RecordingViewer()
    assert play(env, controller, viewer, episodes=1, reset_joint_q=start, realtime=False) == 1
    # the episode ends with the step that reaches the clip's last frame; that step's pose is the reset
    frames_per_step = 30.0 * env.policy_dt
    steps = int(np.ceil((FRAMES - 1) / frames_per_step))
    assert len(viewer.times) == steps  # the reset pose, then every step but the ending one (the pair stands)
    np.testing.assert_allclose(viewer.times, np.arange(steps) * env.policy_dt, atol=1e-9)
    clip = scenes.generate("circling", 0)
    for s, shown in enumerate(viewer.lines):
        starts, ends, _ = shown["demonstration/person1"]
        frame = int(np.floor(s * frames_per_step + 1e-9))
        np.testing.assert_allclose(ends, clip.positions[frame, 1, 1:], atol=1e-6)  # bone j ends at joint j
        assert shown["graph/edges"][0].shape == (3, 3)


class CtrlCViewer(RecordingViewer):
    """A viewer that Ctrl-Cs its own process from inside the state logging of frame ``at``."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.ended = at, 0

    def log_state(self, state) -> None:
        super().log_state(state)
        if len(self.times) == self.at:
            os.kill(os.getpid(), signal.SIGINT)

    def end_frame(self) -> None:
        super().end_frame()
        self.ended += 1


def test_ctrl_c_ends_the_frame_under_way_then_interrupts(tiny_run):
    from buddy_warp.live import play, policy_live
    from buddy_warp.pipeline import RunFolder

    env, controller, start = policy_live(RunFolder(tiny_run))
    viewer = CtrlCViewer(at=3)
    handler = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        play(env, controller, viewer, episodes=None, reset_joint_q=start, realtime=False)
    assert len(viewer.times) == viewer.ended == 3  # frame 3 was finished, no step came after it
    assert signal.getsignal(signal.SIGINT) is handler


def run_cli_in_process(capsys, argv: list[str]) -> tuple[int, str]:
    from train.play import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return exit_info.value.code, capsys.readouterr().err


def old_layout_run(tmp: Path) -> None:
    (tmp / "old").mkdir()
    for name in ("eig.npz", "checkpoint.pt"):
        (tmp / "old" / name).write_bytes(b"")
    (tmp / "old" / "run.json").write_text(json.dumps({"scene": "circling", "bodies": ["stretch", "stretch"]}))


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--scene", "no_such_scene"], "no_such_scene"),
        (["--agents", "stretch,teapot"], "teapot"),
        (["--run", "{tmp}/missing_run"], "missing_run"),
        (["--run", "{tmp}"], "run.json"),
        (["--run", "{tmp}/old"], "agents"),
        (["--episodes", "0"], "--episodes"),
        (["--port", "70000"], "--port 70000"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, names):
    old_layout_run(tmp_path)
    port = [] if "--port" in argv else ["--port", str(free_port())]  # 8080 may be taken on this machine
    code, err = run_cli_in_process(capsys, [a.format(tmp=tmp_path) for a in argv] + port)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error:") and names in err, err


def test_episodes_then_stop_with_the_ik_baseline(capsys, short_eig):
    from train.play import main

    port = free_port()
    main(["--scene", "circling", "--eig", str(short_eig), "--port", str(port), "--episodes", "1"])
    out, err = capsys.readouterr()
    assert f"open http://127.0.0.1:{port}" in out and "IK baseline of circling with stretch,stretch" in out
    assert err.strip().splitlines()[-1] == "stopped after 1 episode"
    assert can_listen(port)  # the server is gone


def start_play(argv: list[str], stderr_path: Path) -> subprocess.Popen:
    """``python -m train.play`` in its own process, stderr into ``stderr_path``, with Ctrl-C delivered
    as to a foreground command (a process started in the background may inherit SIGINT ignored)."""
    with open(stderr_path, "w") as stderr:
        # faulthandler: a process that hangs dumps every thread's stack on SIGABRT (see exit_after_ctrl_c)
        return subprocess.Popen(
            [sys.executable, "-m", "train.play", *argv],
            cwd=REPO, stdout=subprocess.PIPE, stderr=stderr, text=True, env={**os.environ, "PYTHONFAULTHANDLER": "1"},
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )  # fmt: skip


def exit_after_ctrl_c(proc: subprocess.Popen, stderr_path: Path, timeout: float = 60.0) -> None:
    """Ctrl-C ``proc`` and wait for it to exit; one that hangs is aborted, and the test fails with
    the stacks its threads were in (its stderr)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        proc.wait(timeout=30)
        raise AssertionError(f"train.play did not exit within {timeout:g} s of Ctrl-C; its stacks:\n{stderr_path.read_text()}") from None


def stop(proc: subprocess.Popen) -> None:
    """Kill ``proc`` if it still runs: no server outlives a test."""
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


def test_port_in_use_is_one_line_and_exit_2_before_any_work(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = start_play(["--scene", "circling", "--port", str(port)], tmp_path / "stderr.txt")
        try:
            proc.communicate(timeout=STARTUP_S)
        finally:
            stop(proc)
    err = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 2
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert lines == [f"error: --port {port}: already in use on 127.0.0.1; choose another --port"]
    assert "Traceback" not in err


def wait_for_address(proc: subprocess.Popen) -> str:
    """The page's address from the first line the command prints (it prints it once serving)."""
    ready, _, _ = select.select([proc.stdout], [], [], STARTUP_S)
    line = proc.stdout.readline() if ready else ""
    found = re.search(r"http://127\.0\.0\.1:\d+", line)
    assert found, f"train.play printed no address (exit code {proc.poll()}): {line!r}"
    return found.group(0)


#: a pixel counts as coloured when its channels spread this far apart (the floor and the grid are grey)
SATURATED = 60
#: how long the page may take to show the scene (meshes and frames arrive over the websocket)
RENDER_S = 90


def coloured_near(rgb: np.ndarray, color: tuple[float, float, float], tolerance: float = 40.0) -> np.ndarray:
    return np.linalg.norm(rgb - np.asarray(color) * 255.0, axis=-1) < tolerance


def what_the_canvas_lacks(png: Path) -> list[str]:
    """Why the screenshot ``png`` (1280 x 720) does not show the scene; empty when it does."""
    from matplotlib.image import imread

    rgb = (imread(png)[..., :3] * 255.0).astype(np.float64)  # [720, 1280, 3]
    # the camera looks at the pair's midpoint: the middle of the canvas, left of the controls panel
    middle = rgb[150:650, 340:900]
    if middle.std() < 10.0:
        return [f"the canvas is blank (pixel std {middle.std():.1f})"]
    ghosts = [coloured_near(middle, PERSON_COLORS[p]) for p in range(2)]
    spread = middle.max(axis=-1) - middle.min(axis=-1)
    bodies = int(((spread > SATURATED) & ~ghosts[0] & ~ghosts[1]).sum())
    lacks = [f"person {p}'s ghost ({int(g.sum())} pixels of its colour)" for p, g in enumerate(ghosts) if g.sum() < 50]
    return lacks + ([f"the bodies ({bodies} coloured pixels besides the ghosts)"] if bodies < 2000 else [])


@pytest.mark.skipif(not CHROMIUM.exists(), reason="no browser: Debian's chromium is not installed (.ci/run installs it)")
def test_page_shows_the_bodies_and_the_ghosts_in_a_headless_browser(tiny_run, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the [test] extra has it)")

    port = free_port()
    proc = start_play(["--run", str(tiny_run), "--port", str(port)], tmp_path / "stderr.txt")
    shot = tmp_path / "page.png"
    try:
        url = wait_for_address(proc)
        with sync_api.sync_playwright() as pw:
            # Playwright gives the browser a new empty profile; the flags keep it off every network
            browser = pw.chromium.launch(
                executable_path=str(CHROMIUM), headless=True,
                args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                      "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader"],
            )  # fmt: skip
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 720})
                page.goto(url)
                page.wait_for_selector("canvas", timeout=RENDER_S * 1000)
                deadline = time.monotonic() + RENDER_S
                while True:
                    page.screenshot(path=str(shot))
                    lacks = what_the_canvas_lacks(shot)
                    if not lacks or time.monotonic() > deadline:
                        break
                    time.sleep(1.0)
            finally:
                browser.close()
        exit_after_ctrl_c(proc, tmp_path / "stderr.txt")
    finally:
        stop(proc)
    assert not lacks, f"the page does not show {'; '.join(lacks)}: see {shot}"
    err = (tmp_path / "stderr.txt").read_text()
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "interrupted", err
    assert can_listen(port)  # the server is gone
