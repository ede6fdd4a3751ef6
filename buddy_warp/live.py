"""Watching a pair live in the browser: one world of an ``InteractionEnv`` stepped by a controller
(a run's trained policy, the IK-retargeting baseline) in real time and served through Newton's viser
viewer (``newton.viewer.ViewerViser``), with the demonstration's two skeletons ghosted over the
simulated bodies and the embedded graph's edges drawn between the agents' vertices.

Every episode starts at the clip's first frame without reset noise and plays to its last frame (or
to a fall), then the next one starts; ``play`` stops after ``episodes`` or when the viewer closes.

    env, controller, start = policy_live(RunFolder(path))
    viewer = start_viewer("127.0.0.1", 8080)      # a BuddyError if the port is taken
    try:
        play(env, controller, viewer, episodes=1, reset_joint_q=start)
    finally:
        close_viewer(viewer)
"""

from __future__ import annotations

import contextlib
import errno
import io
import signal
import socket
import threading
import time

import numpy as np
import torch
import warp as wp
from newton.viewer import ViewerViser

from buddy_warp.baselines import Controller, ik_controller, ik_trajectories, policy_controller
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.env import EnvConfig, InteractionEnv
from buddy_warp.errors import BuddyError
from buddy_warp.export.colors import PERSON_COLORS, edge_colors
from buddy_warp.export.playback import vertex_positions, vertex_table
from buddy_warp.pipeline import RunFolder, make_env, whole_clip_config
from buddy_warp.skeleton import BONES

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080
#: the ghosts' joint radius (m); line widths in the viewer's units (viser draws 100 px per unit)
GHOST_JOINT_RADIUS = 0.025
GHOST_LINE_WIDTH = 0.03
EDGE_LINE_WIDTH = 0.02
#: camera: looking along +Y at the pair's starting midpoint, from above, this far away (m)
CAMERA_PITCH_DEG = -20.0
CAMERA_YAW_DEG = 90.0
CAMERA_DISTANCE = 5.0  # the viewer's first pivot distance: the pivot lands on the midpoint
#: how long a paused viewer waits between looks at its pause button (s)
PAUSED_POLL_S = 0.05


def policy_live(folder: RunFolder, device: str = "cpu") -> tuple[InteractionEnv, Controller, None]:
    """(env of one world, the run's policy as a controller, no start pose): the run rebuilt from its
    folder, episodes as long as its clip."""
    _, env, policy, _ = folder.rebuild(1, device, 0, whole_clip=True)
    return env, policy_controller(env, policy), None


def ik_live(
    graph: EmbeddedGraph, agents: tuple[str, str], device: str = "cpu"
) -> tuple[InteractionEnv, Controller, tuple[torch.Tensor, torch.Tensor]]:
    """(env of one world, the IK-retargeting baseline PD-tracked by it, the agents' starting joint
    coordinates [coords_a] each): the baseline of ``agents`` on ``graph``."""
    env = make_env(agents, graph, 1, device, 0, whole_clip_config(EnvConfig(), graph))
    trajectories = ik_trajectories(graph.clip, env.embodiments)
    start = (torch.as_tensor(trajectories[0][0], device=device), torch.as_tensor(trajectories[1][0], device=device))
    return env, ik_controller(env, trajectories), start


def check_episodes(episodes: int | None) -> None:
    """A BuddyError unless ``episodes`` is None (no end) or at least one."""
    if episodes is not None and episodes < 1:
        raise BuddyError(f"--episodes {episodes}: need at least one episode")


def check_port_free(host: str, port: int) -> None:
    """A BuddyError unless a server could listen on ``host``:``port`` now. Checked before the viewer
    starts because viser moves on to the next free port without saying so."""
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise BuddyError(f"--port {port!r}: expected a port number in 1..65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise BuddyError(f"--host {host}: not a known address ({exc.strerror})") from None
    family, kind, proto, _, address = infos[0]
    probe = socket.socket(family, kind, proto)
    try:
        # the same option the server binds with: a port left in TIME_WAIT is free, a listening one is not
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind(address)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise BuddyError(f"--port {port}: already in use on {host}; choose another --port") from None
        raise BuddyError(f"--host {host} --port {port}: cannot listen there ({exc.strerror or exc})") from None
    finally:
        probe.close()


def start_viewer(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT):
    """A ``newton.viewer.ViewerViser`` serving on ``host``:``port`` (its ``url`` is the page); a
    BuddyError if that port is taken."""
    check_port_free(host, port)
    with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: the caller prints the address itself
        viewer = ViewerViser(host=host, port=port, label="buddy-warp live", verbose=False)
    if viewer.server.get_port() != port:  # taken between the check and the start
        close_viewer(viewer)
        raise BuddyError(f"--port {port}: already in use on {host}; choose another --port")
    return viewer


def close_viewer(viewer) -> None:
    """Stop the viewer's server; viser's own farewell line is not this command's output."""
    with contextlib.redirect_stdout(io.StringIO()):
        viewer.close()


def _vec3(points: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3)


def aim_camera(viewer, graph: EmbeddedGraph) -> None:
    """Point the viewer at the midpoint of the two people's pelvises at the clip's first frame."""
    middle = graph.clip.positions[0, :, 0].mean(axis=0).astype(np.float64)  # [3]
    pitch, yaw = np.deg2rad(CAMERA_PITCH_DEG), np.deg2rad(CAMERA_YAW_DEG)
    front = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    viewer.set_camera(wp.vec3(*(middle - CAMERA_DISTANCE * front)), CAMERA_PITCH_DEG, CAMERA_YAW_DEG)


def overlay_lines(
    graph: EmbeddedGraph, frame: int, vertices: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """What is drawn over the bodies at reference ``frame``, by name: (starts [n, 3], ends [n, 3],
    colours [n, 3] in [0, 1]). "demonstration/person{p}": person p's bones; "graph/edges": the
    graph's edges of that frame between the agents' ``vertices`` [2, 22, 3] (vertex i of agent 0 to
    vertex j of agent 1)."""
    pos = graph.clip.positions[frame]  # [2, 22, 3]
    lines = {}
    for p in range(2):
        color = np.broadcast_to(np.asarray(PERSON_COLORS[p], dtype=np.float32), (len(BONES), 3))
        lines[f"demonstration/person{p}"] = (pos[p, BONES[:, 0]], pos[p, BONES[:, 1]], color)
    edges = np.asarray(graph.edge_index[frame])  # [k, 2]
    lines["graph/edges"] = (vertices[0, edges[:, 0]], vertices[1, edges[:, 1]], edge_colors(edges))
    return lines


def _draw(
    viewer, env: InteractionEnv, vertex_body: np.ndarray, vertex_offset: np.ndarray, frame: int, time_s: float
) -> None:
    body_q = env.body_q[0].detach().cpu().numpy()[None]  # [1, bodies, 7]
    vertices = vertex_positions(body_q, vertex_body, vertex_offset)[0]  # [2, 22, 3]
    viewer.begin_frame(time_s)
    viewer.log_state(env.state_0)
    for name, (starts, ends, colors) in overlay_lines(env.eig, frame, vertices).items():
        width = EDGE_LINE_WIDTH if name.startswith("graph") else GHOST_LINE_WIDTH
        viewer.log_lines(name, _vec3(starts), _vec3(ends), _vec3(colors), width)
    pos = env.eig.clip.positions[frame]
    for p in range(2):
        viewer.log_points(f"demonstration/person{p}_joints", _vec3(pos[p]), GHOST_JOINT_RADIUS, PERSON_COLORS[p])
    viewer.end_frame()


@contextlib.contextmanager
def ctrl_c_between_steps():
    """Within: Ctrl-C sets the yielded event instead of raising, and a KeyboardInterrupt is raised on
    leaving (unless another exception leaves first). Ctrl-C raised at an arbitrary point of the loop
    can land in a finaliser (a Warp array's ``__del__``), where Python prints it and drops it, and
    the loop would play on; the loop checks the event between steps instead. Off the main thread,
    where no signal handler can be set, the event stays clear and Ctrl-C raises as usual."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
    if stop.is_set():
        raise KeyboardInterrupt


def play(
    env: InteractionEnv,
    controller: Controller,
    viewer,
    episodes: int | None = None,
    reset_joint_q: tuple[torch.Tensor, torch.Tensor] | None = None,
    realtime: bool = True,
) -> int:
    """Play world 0 of ``env`` with ``controller`` into ``viewer`` (any Newton viewer), ``episodes``
    episodes (None: until the viewer closes). Each starts at the clip's first frame
    (``reset_joint_q``: the agents' starting coordinates, else the aligned neutral pose) and lasts
    until the env ends it: at the clip's last frame (the env's episodes must be long enough) or at a
    fall. Every step is shown but the ending one (the env has reset the world by then), when its
    simulated time is due (``realtime``; a late step is not made up for) or at once. While the
    viewer is paused no step is taken. Ctrl-C ends the step under way and its frame, then raises
    KeyboardInterrupt. Returns the number of episodes finished."""
    check_episodes(episodes)
    act, step = controller
    vertex_body, vertex_offset = vertex_table(env.world)
    aim_camera(viewer, env.eig)
    viewer.set_model(env.model)
    finished = 0
    with torch.no_grad(), ctrl_c_between_steps() as stop:
        while not stop.is_set() and viewer.is_running() and (episodes is None or finished < episodes):
            obs = env.reset_to(0, joint_q=reset_joint_q, noise=False)
            _draw(viewer, env, vertex_body, vertex_offset, 0, 0.0)
            due = time.perf_counter()
            s = 0
            while viewer.is_running():
                if stop.is_set():
                    return finished
                if not viewer.should_step():
                    time.sleep(PAUSED_POLL_S)
                    due = time.perf_counter()
                    continue
                obs, _, done, info = step(act(obs))
                s += 1
                if bool(done[0]):  # the clip's end or a fall: the env has already reset the world
                    break
                viewer.log_scalar("r_ic", float(info["r_ic"][0]))
                _draw(viewer, env, vertex_body, vertex_offset, int(info["frame"][0]), s * env.policy_dt)
                if realtime:
                    due += env.policy_dt
                    wait = due - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                    else:
                        due = time.perf_counter()
            finished += 1
    return finished
