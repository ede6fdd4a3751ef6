"""Video export: the simulated pair ray-traced on a floor, the demonstration ghosted over it, the
graph's edges drawn, time and r_ic in a corner; written as .mp4 (H.264) or .gif, headless on the CPU.

Bodies are rendered by Newton's Warp ray tracer (``newton.sensors.SensorCamera``) from a model
built out of the playback's own collision shapes (``stage_model``: one body per trajectory body,
each agent in its colour, a ground plane with a metric grid), so the video shows exactly what the USD and
rerun exports hold. The demonstration's two skeletons, the embedded graph's edges between the
demonstrators (faint) and between the agents' graph vertices (solid), and the text are drawn onto
each image with Pillow after projecting the 3-D points through the same pinhole camera. Overlays
are drawn on top of the bodies, like a ghost, without depth test.

The camera (``follow_camera``) looks at the pair from the side their first-frame line is seen
broadside, from above at ``ELEVATION``; its target follows the pair's smoothed centre and its
distance is fixed for the clip, the smallest that keeps every drawn point of every frame in view.

Encoders: imageio-ffmpeg's own ffmpeg binary for .mp4 (libx264, yuv420p, so browsers play it);
Pillow for .gif, resampled to ``GIF_FPS`` (GIF delays are whole centiseconds). Both written
through a temporary file renamed onto the target.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from buddy_warp.atomic import atomic_path
from buddy_warp.eig import EmbeddedGraph
from buddy_warp.errors import BuddyError
from buddy_warp.export.colors import AGENT_COLORS, PERSON_COLORS, edge_colors
from buddy_warp.export.playback import Playback
from buddy_warp.export.trajectory import (
    GEO_BOX,
    GEO_CAPSULE,
    GEO_CONE,
    GEO_CYLINDER,
    GEO_ELLIPSOID,
    GEO_PLANE,
    GEO_SPHERE,
    AgentTrajectory,
)
from buddy_warp.export.usd import check_frames, edge_endpoints
from buddy_warp.quat import matrix_to_quat
from buddy_warp.skeleton import BONES

VIDEO_SUFFIXES = (".mp4", ".gif")
DEFAULT_VIDEO_SIZE = (640, 360)  # width, height [px]
GIF_FPS = 20.0  # a whole number of centiseconds per frame
FOV_Y = math.radians(35.0)  # vertical field of view
ELEVATION = math.radians(14.0)  # camera pitch below the horizon: low, so uprights stay upright
FRAME_MARGIN = 1.12  # distance factor beyond the tightest fit, so limbs never touch the border
SMOOTH_SECONDS = 1.0  # window of the camera target's moving average
SKY_RGB = (196, 212, 230)
GROUND_RGB = (0.62, 0.62, 0.60)
GRID_STEP = 0.5  # metres between the floor's grid lines
FILMSTRIP_FRAMES = 5
FILMSTRIP_WIDTH = 240  # px per frame of a filmstrip
GRID_LINE = 0.012  # metres: half width of a grid line near the camera
GRID_DARKEN = 0.28  # fraction of the floor's brightness a grid line takes away
GRID_FADE = 25.0  # metres of ray length over which the grid fades out, against moire
#: light direction in the camera's (right, forward, up) axes: from above the camera's left shoulder,
#: so the sides facing the camera are lit and shadows fall behind the pair
LIGHT_DIRECTION = (0.35, 0.45, -0.82)
GHOST_ALPHA = 140  # opacity of the demonstration's skeletons
DEMO_EDGE_ALPHA = 90  # opacity of the edges between the demonstrators
MP4_CRF = 20  # libx264 constant-rate factor: visually lossless for flat-shaded frames


def check_video_size(width: int, height: int) -> tuple[int, int]:
    """Even sizes of at least 16 px (H.264's 4:2:0 chroma needs even sides)."""
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise BuddyError(f"video size {width}x{height}: width and height must be even and at least 16 px")
    return int(width), int(height)


def stage_model(agents: Sequence[AgentTrajectory], device: str = "cpu"):
    """A Newton model of the agents' bodies and shapes alone (no joints needed: bodies are posed from
    ``body_q``) on a ground plane. Bodies in agent order, each agent's shapes in ``AGENT_COLORS``;
    the ground plane is shape 0. Returns the finalized ``newton.Model``."""
    import newton
    import warp as wp

    builder = newton.ModelBuilder()
    builder.add_ground_plane(color=GROUND_RGB)
    for a, agent in enumerate(agents):
        color = AGENT_COLORS[a % len(AGENT_COLORS)]
        bodies = [builder.add_body(mass=1.0, label=f"{agent.name}/{name}") for name in agent.body_names]
        for s in range(len(agent.shape_body)):
            pose = agent.shape_transform[s]
            xform = wp.transform(wp.vec3(*map(float, pose[:3])), wp.quat(*map(float, pose[3:])))
            sx, sy, sz = (float(v) for v in agent.shape_scale[s])
            kind = int(agent.shape_type[s])
            common = dict(xform=xform, color=color)
            body = bodies[int(agent.shape_body[s])]
            if kind == GEO_SPHERE:
                builder.add_shape_sphere(body, radius=sx, **common)
            elif kind == GEO_ELLIPSOID:
                builder.add_shape_ellipsoid(body, rx=sx, ry=sy, rz=sz, **common)
            elif kind == GEO_BOX:
                builder.add_shape_box(body, hx=sx, hy=sy, hz=sz, **common)
            elif kind == GEO_CAPSULE:
                builder.add_shape_capsule(body, radius=sx, half_height=sy, **common)
            elif kind == GEO_CYLINDER:
                builder.add_shape_cylinder(body, radius=sx, half_height=sy, **common)
            elif kind == GEO_CONE:
                builder.add_shape_cone(body, radius=sx, half_height=sy, **common)
            elif kind == GEO_PLANE:
                builder.add_shape_plane(body=body, width=sx, length=sy, **common)
    return builder.finalize(device=device)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera per frame: ``eye`` [T, 3] world position, ``rotation`` [3, 3] whose columns
    are the camera's right, up and backward axes in world coordinates (it looks along -column 2, the
    USD/OpenGL convention of ``SensorCamera``), vertical field of view ``fov_y`` [rad], image size."""

    eye: np.ndarray
    rotation: np.ndarray
    fov_y: float
    width: int
    height: int

    def transform(self, t: int) -> np.ndarray:
        """Frame ``t``'s camera pose as a Newton transform [7] (position, quaternion xyzw)."""
        return np.concatenate([self.eye[t], matrix_to_quat(self.rotation)]).astype(np.float32)

    def light_direction(self, local: tuple[float, float, float]) -> tuple[float, float, float]:
        """A world direction [3] from one given in the camera's horizontal right, horizontal forward
        and world up axes."""
        right = self.rotation[:, 0]
        forward = np.cross(np.array([0.0, 0.0, 1.0]), right)
        d = local[0] * right + local[1] * forward + local[2] * np.array([0.0, 0.0, 1.0])
        return tuple(float(x) for x in d / np.linalg.norm(d))

    def project(self, points: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates [..., 2] (x right, y down, pixel centres at +0.5) of world points
        [..., 3] at frame ``t``, and whether each lies in front of the camera [...]."""
        cam = (np.asarray(points, dtype=np.float64) - self.eye[t]) @ self.rotation  # camera-frame coordinates
        depth = -cam[..., 2]
        front = depth > 1e-6
        h = math.tan(self.fov_y / 2.0)
        safe = np.where(front, depth, 1.0)
        u = cam[..., 0] / safe / (2.0 * h * self.width / self.height)
        v = -cam[..., 1] / safe / (2.0 * h)
        return np.stack([(u + 0.5) * self.width, (v + 0.5) * self.height], axis=-1), front


def follow_camera(
    points: np.ndarray, facing: np.ndarray, fps: float, width: int, height: int, fov_y: float = FOV_Y
) -> Camera:
    """The camera of the module docstring for points [T, n, 3] to keep in view and ``facing`` [2, 3],
    the two agents' first-frame positions (the camera looks across the line between them)."""
    points = np.asarray(points, dtype=np.float64)
    centre = 0.5 * (points.min(axis=1) + points.max(axis=1))  # [T, 3]
    half = max(1, int(round(SMOOTH_SECONDS * fps / 2)))
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.pad(centre, ((half, half), (0, 0)), mode="edge")
    target = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(3)], axis=-1)

    across = np.asarray(facing[1] - facing[0], dtype=np.float64)
    across[2] = 0.0
    if np.linalg.norm(across) < 1e-6:
        across = np.array([1.0, 0.0, 0.0])
    right = across / np.linalg.norm(across)
    ground_back = np.cross(right, np.array([0.0, 0.0, 1.0]))  # horizontal, from the pair toward the camera
    back = math.cos(ELEVATION) * ground_back + math.sin(ELEVATION) * np.array([0.0, 0.0, 1.0])
    up = np.cross(back, right)
    rotation = np.stack([right, up, back], axis=1)

    # the distance at which every point fits: per point, solve for the depth that puts it on the
    # image border, horizontally and vertically, with the target at the image centre
    rel = (points - target[:, None]) @ rotation  # [T, n, 3] camera-frame offsets from the target
    tan_y = math.tan(fov_y / 2.0)
    tan_x = tan_y * width / height
    need = np.maximum(np.abs(rel[..., 0]) / tan_x, np.abs(rel[..., 1]) / tan_y) + rel[..., 2]
    distance = FRAME_MARGIN * max(float(need.max()), 0.5)
    return Camera(target + distance * back, rotation, fov_y, width, height)


class VideoRenderer:
    """Renders the frames of a playback: ``bodies(t)`` the ray-traced bodies alone, ``frame(t)`` with
    the overlays. uint8 RGB images [height, width, 3]."""

    def __init__(
        self,
        graph: EmbeddedGraph,
        playback: Playback,
        width: int = DEFAULT_VIDEO_SIZE[0],
        height: int = DEFAULT_VIDEO_SIZE[1],
        title: str | None = None,
    ) -> None:
        import warp as wp
        from newton.sensors import SensorCamera

        check_frames(graph, playback.agents, playback.vertices)
        self.width, self.height = check_video_size(width, height)
        self.graph = graph
        self.playback = playback
        self.title = title if title is not None else f"{graph.scene}: {' + '.join(a.embodiment for a in playback.agents)}"
        self.model = stage_model(playback.agents)
        self.body_q = np.concatenate([a.body_q for a in playback.agents], axis=1)  # [T, bodies, 7]
        self.state = self.model.state()

        demo = graph.clip.positions.reshape(graph.num_frames, -1, 3)
        bodies = self.body_q[..., :3]
        facing = np.stack([a.body_q[0, 0, :3] for a in playback.agents[:2]])
        self.camera = follow_camera(np.concatenate([demo, bodies], axis=1), facing, graph.fps, self.width, self.height)

        self.sensor = SensorCamera(self.model)
        self.sensor.create_default_light(enable_shadows=True, direction=wp.vec3f(*self.camera.light_direction(LIGHT_DIRECTION)))
        config = SensorCamera.RenderConfig()
        config.enable_shadows = True
        self.config = config
        self.clear = SensorCamera.ClearData(clear_color=pack_rgba(SKY_RGB))
        self.rays = SensorCamera.compute_camera_rays_pinhole(self.width, self.height, camera_fov=self.camera.fov_y, device=self.model.device)
        self.color = self.sensor.allocate_image_color(1, self.width, self.height)
        self.depth = self.sensor.allocate_image_depth(1, self.width, self.height)
        self.shape = self.sensor.allocate_image_shape_index(1, self.width, self.height)
        self.ray_world = self.rays.numpy()[:, :, 0, 1] @ self.camera.rotation.T  # [H, W, 3] unit directions
        self.pixel_world = 2.0 * math.tan(self.camera.fov_y / 2.0) / self.height  # ray spread per pixel [rad]
        self.pose = wp.zeros(1, dtype=wp.transformf, device=self.model.device)
        self.font = ImageFont.load_default(size=max(10, self.height // 26))
        self.r_ic = playback.reward_terms.get("r_ic")

    @property
    def num_frames(self) -> int:
        return self.graph.num_frames

    def bodies(self, t: int) -> np.ndarray:
        """Frame ``t`` ray-traced: the bodies on the gridded floor under the sky, no overlay."""
        self.state.body_q.assign(self.body_q[t])
        self.model.bvh_refit_shapes(self.state)
        self.pose.assign(self.camera.transform(t)[None])
        self.sensor.update(
            self.state, self.pose, self.rays, color_image=self.color, depth_image=self.depth,
            shape_index_image=self.shape, clear_data=self.clear, render_config=self.config,
        )  # fmt: skip
        rgba = self.color.numpy()[0].view(np.uint8).reshape(self.height, self.width, 4)
        image = rgba[..., :3].astype(np.float32)
        floor = self.shape.numpy()[0] == 0  # the ground plane is shape 0 (``stage_model``)
        depth = self.depth.numpy()[0][floor]
        hit = self.camera.eye[t] + self.ray_world[floor] * depth[:, None]  # [n, 3] floor points
        offset = np.abs(hit[:, :2] / GRID_STEP - np.round(hit[:, :2] / GRID_STEP)) * GRID_STEP  # to the nearest line
        half = np.maximum(GRID_LINE, 0.5 * self.pixel_world * depth)
        on_line = (offset.min(axis=1) < half[:]) * np.clip(1.0 - depth / GRID_FADE, 0.0, 1.0)
        image[floor] *= (1.0 - GRID_DARKEN * on_line)[:, None]
        return image.round().astype(np.uint8)

    def frame(self, t: int) -> np.ndarray:
        """Frame ``t`` with the demonstration ghost, the edges and the text."""
        image = Image.fromarray(self.bodies(t)).convert("RGBA")
        layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
        draw = ImageDraw.Draw(layer)
        line = max(1, self.height // 180)
        demo = self.graph.clip.positions[t]  # [2, 22, 3]
        edges = self.graph.edge_index[t : t + 1]
        colors = [rgb8(c) for c in edge_colors(edges[0])]
        self._segments(draw, edge_endpoints(demo[None], edges)[0], t, colors, DEMO_EDGE_ALPHA, line)
        for p in range(2):
            self._segments(draw, demo[p][BONES], t, [rgb8(PERSON_COLORS[p])] * len(BONES), GHOST_ALPHA, line + 1)
            self._points(draw, demo[p], t, rgb8(PERSON_COLORS[p]), GHOST_ALPHA, line + 1)
        if self.playback.vertices is not None:
            self._segments(draw, edge_endpoints(self.playback.vertices[t][None], edges)[0], t, colors, 255, line + 1)
        self._text(draw, t)
        return np.asarray(Image.alpha_composite(image, layer).convert("RGB"))

    def frames(self, indices: Sequence[int] | None = None) -> Iterator[np.ndarray]:
        for t in range(self.num_frames) if indices is None else indices:
            yield self.frame(int(t))

    def _segments(self, draw, ends: np.ndarray, t: int, colors, alpha: int, width: int) -> None:
        """Segments [n, 2, 3] in world coordinates, one colour each."""
        px, front = self.camera.project(ends, t)
        for (a, b), ok, color in zip(px, front.all(axis=-1), colors):
            if ok:
                draw.line([tuple(a), tuple(b)], fill=(*color, alpha), width=width)

    def _points(self, draw, points: np.ndarray, t: int, color, alpha: int, radius: int) -> None:
        px, front = self.camera.project(points, t)
        for (x, y), ok in zip(px, front):
            if ok:
                draw.ellipse([x - radius, y - radius, x + radius, y + radius], fill=(*color, alpha))

    def _text(self, draw, t: int) -> None:
        r = None if self.r_ic is None else float(self.r_ic[t])
        reward = "r_ic  n/a" if r is None or not math.isfinite(r) else f"r_ic  {r:.3f}"
        lines = [self.title, f"t  {t / self.graph.fps:5.2f} s", reward]
        if self.playback.source:
            lines.insert(1, shorten(self.playback.source, max(24, self.width // 9)))
        pad = max(4, self.height // 60)
        box = draw.multiline_textbbox((pad, pad), "\n".join(lines), font=self.font)
        draw.rectangle([box[0] - pad // 2, box[1] - pad // 2, box[2] + pad // 2, box[3] + pad // 2], fill=(20, 24, 30, 150))
        draw.multiline_text((pad, pad), "\n".join(lines), font=self.font, fill=(255, 255, 255, 255))


def write_video(
    path: str | os.PathLike,
    graph: EmbeddedGraph,
    playback: Playback,
    *,
    width: int = DEFAULT_VIDEO_SIZE[0],
    height: int = DEFAULT_VIDEO_SIZE[1],
    title: str | None = None,
    progress: bool = False,
) -> Path:
    """Render the whole clip of ``playback`` (T frames, the clip's) over ``graph``'s demonstration
    and write it to ``path`` (.mp4 at the clip's fps, .gif at ``GIF_FPS``), atomically. Returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise BuddyError(f"{path}: a video must end in {' or '.join(VIDEO_SUFFIXES)}")
    renderer = VideoRenderer(graph, playback, width, height, title)
    if suffix == ".gif":
        fps = min(GIF_FPS, graph.fps)
        count = int(math.floor((graph.num_frames - 1) / graph.fps * fps)) + 1
        indices = np.minimum(np.round(np.arange(count) * graph.fps / fps).astype(int), graph.num_frames - 1)
    else:
        fps, indices = graph.fps, np.arange(graph.num_frames)
    frames = renderer.frames(indices)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, total=len(indices), desc="rendering video", leave=False)
    try:
        with atomic_path(path) as tmp:
            if suffix == ".gif":
                write_gif(tmp, frames, fps)
            else:
                write_mp4(tmp, frames, fps)
    except OSError as exc:
        raise BuddyError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


def write_mp4(path: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    """H.264 frames streamed into imageio-ffmpeg's encoder (its own ffmpeg binary)."""
    import imageio_ffmpeg

    writer = None
    for frame in frames:
        if writer is None:
            h, w = frame.shape[:2]
            writer = imageio_ffmpeg.write_frames(
                str(path), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=2,
                output_params=["-crf", str(MP4_CRF), "-movflags", "+faststart"], quality=None,
            )  # fmt: skip
            writer.send(None)
        writer.send(np.ascontiguousarray(frame))
    if writer is not None:
        writer.close()


def write_gif(path: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    """An endlessly looping GIF, each frame reduced to its own adaptive palette without dithering
    (flat shading compresses best undithered)."""
    images = [Image.fromarray(f).quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0, optimize=True)


def filmstrip(video: str | os.PathLike, path: str | os.PathLike, count: int = FILMSTRIP_FRAMES, width: int = FILMSTRIP_WIDTH) -> Path:
    """``count`` evenly spaced frames of ``video`` (an .mp4), first and last included, each scaled
    to ``width`` pixels and set side by side in one PNG at ``path`` (atomically): the still a
    report shows where a video cannot be embedded. Decoded by imageio-ffmpeg's own ffmpeg, the
    frames streamed so a long video is never held whole. Returns ``path``."""
    import imageio_ffmpeg

    video, path = Path(video), Path(path)
    if count < 1 or width < 16:
        raise BuddyError(f"filmstrip: count {count} and width {width} must be >= 1 and >= 16")
    try:
        total = imageio_ffmpeg.count_frames_and_secs(str(video))[0]
        reader = imageio_ffmpeg.read_frames(str(video))
        w, h = next(reader)["size"]
    except (OSError, RuntimeError, StopIteration, KeyError) as exc:
        raise BuddyError(f"{video}: not a readable video ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    if total < 1:
        raise BuddyError(f"{video}: a video without frames")
    wanted = {int(round(i)): k for k, i in enumerate(np.linspace(0, total - 1, count))}
    height = max(1, round(h * width / w))
    strip = Image.new("RGB", (width * len(wanted), height), SKY_RGB)
    for index, raw in enumerate(reader):
        if index in wanted:
            frame = Image.frombytes("RGB", (w, h), raw).resize((width, height), Image.Resampling.LANCZOS)
            strip.paste(frame, (wanted[index] * width, 0))
    reader.close()
    with atomic_path(path) as tmp:
        strip.save(tmp, format="PNG", optimize=True)
    return path


def shorten(text: str, length: int) -> str:
    return text if len(text) <= length else text[: length - 3] + "..."


def pack_rgba(rgb: tuple[int, int, int]) -> int:
    """An opaque colour as the camera's packed uint32 (red in the lowest byte)."""
    r, g, b = rgb
    return int(r) | int(g) << 8 | int(b) << 16 | 255 << 24


def rgb8(color) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in color)

