"""Measures of an interaction that a person would judge, computed the same way on the demonstration
and on any pair of agents (a policy, the IK-retargeting baseline, the zero action).

A pair's motion over a clip is a ``PairMotion``: the world positions of the 22 SMPL joints'
counterparts of each member ([T, 2, 22, 3]: the demonstrators' joints, or the agents' graph vertices
through ``buddy_warp.embodiments.correspond``), each root's heading, height and uprightness, and each
body's size L (its morphology length: a demonstrator's rest pelvis height scaled by their bones, an
embodiment's neutral root-vertex height). ``interaction_measures(reference, agents, edges, fps)``
compares the agents with the demonstration. Every threshold is a fixed fraction of L (but for the
surfaces' touching distance, a physical one), so one ``SemanticConfig`` serves every scene and
every body size:

- contact: end effector i of one member and end effector j of the other (head, wrists, feet) touch
  when closer than ``contact_radius * L_pair / L_smpl`` (``contact_radius`` metres at the SMPL rest
  size, ``L_pair`` the mean of the two members' L): the demonstrators, known by their joints alone.
  A motion that carries its end effectors' surface distances (``end_effector_gap``: simulated
  agents, ``buddy_warp.touch``) touches where the surfaces come within ``touch_gap`` instead, and
  its gaps are those surface distances. ``contact_recall``: of the demonstration's
  frames with a touching pair, the fraction where the agents touch at one of that frame's pairs
  (the same joints through the correspondence); ``false_contact``: of the agents' frames with a
  touching pair, the fraction where the demonstration has none. ``contact_height``: where the
  hands meet (m), the mean height of the midpoint of the closest touching pair of hands (one
  member's wrist within the contact distance of the other's) over the frames with such a pair.
  ``contact_gap``: how near the agents come where they miss, the median over the demonstration's
  contact frames of the agents' distance (m) between the nearest of that frame's touching end
  effectors, beside ``contact_distance``, the distance below which they count as touching (m; for
  surfaces, ``touch_gap``).
- relative motion: the horizontal root-to-root distance / L_pair and the relative heading over time
  against the demonstration's (error statistics), and the angle swept around each other (the
  unwrapped bearing of the root-to-root vector, last frame minus first).
- timing: the lag (frames, seconds; positive: the agents are late) in ``[-max_lag_s, max_lag_s]``
  at which the agents' edge-length signals (every edge the graph uses, length / L_pair) agree best
  with the demonstration's, and the agreement there: Pearson's correlation over all edges (each
  edge centred) and the concordance, which also asks for the demonstration's amplitude (so a pair
  that barely moves does not score on the shape of its jitter); the lag is the concordance's best.
- posture: ``fell`` (a root below its fall height, or the motion ended early), the first such frame,
  and ``upright_fraction``: frames and members with the root above its fall height and tilted less
  than ``max_tilt_deg``.

Frames where ``valid`` is false (after an early end) count as fallen, as missed contact and as no
contact; the error statistics and the timing use the valid frames only. A measure without a
defined value (no contact in the demonstration, no valid frame) is None.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from buddy_warp.errors import BuddyError
from buddy_warp.quat import person_heading, yaw_of
from buddy_warp.skeleton import END_EFFECTOR_JOINTS, END_EFFECTORS, JOINT_INDEX, NUM_JOINTS, REST_OFFSETS

#: the SMPL rest size the contact radius is given at: its pelvis height (m)
SMPL_LENGTH = float(REST_OFFSETS[0, 2])
_HANDS = np.array([JOINT_INDEX["l_wrist"], JOINT_INDEX["r_wrist"]])
_EE_HANDS = np.array([END_EFFECTORS.index("l_wrist"), END_EFFECTORS.index("r_wrist")])
_PELVIS, _NECK = JOINT_INDEX["pelvis"], JOINT_INDEX["neck"]


@dataclass(frozen=True)
class SemanticConfig:
    """The measures' fixed constants (the same for every scene; module docstring).

    contact_radius: end effectors closer than this touch (m, at the SMPL rest size; scaled by L).
    touch_gap: end-effector surfaces closer than this touch (m; motions with ``end_effector_gap``).
    max_lag_s: the largest timing lag searched (s). min_overlap: the least fraction of the valid
    frames a lag must keep paired. max_tilt_deg: a root tilted more than this is not upright.
    demonstrator_fall_fraction: a demonstrator's pelvis below this fraction of L has fallen (the
    SMPL humanoid embodiment's rule).
    """

    contact_radius: float = 0.10
    touch_gap: float = 0.01
    max_lag_s: float = 1.0
    min_overlap: float = 0.5
    max_tilt_deg: float = 45.0
    demonstrator_fall_fraction: float = 0.55

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class PairMotion:
    """One pair over T frames, as the measures see it.

    vertices: [T, 2, 22, 3] world positions of the SMPL joints' counterparts (m). heading: [T, 2]
    each member's facing angle about +Z (rad, 0 faces +X). lengths: [2] each body's L (m).
    root_height: [T, 2] height of the body the fall rule reads (m). root_up: [T, 2] z of that body's
    up axis. fall_height: [2] the root height below which a member has fallen (m). valid: [T] bool,
    false after an early end. end_effector_gap: [T, 5, 5] or None, the signed distance (m) between
    the surfaces of end effector i of member 0 and end effector j of member 1
    (``skeleton.END_EFFECTORS`` order), where the bodies have surfaces.
    """

    vertices: np.ndarray
    heading: np.ndarray
    lengths: np.ndarray
    root_height: np.ndarray
    root_up: np.ndarray
    fall_height: np.ndarray
    valid: np.ndarray
    end_effector_gap: np.ndarray | None = None

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 4 or v.shape[1:] != (2, NUM_JOINTS, 3) or v.shape[0] < 2:
            raise BuddyError(f"PairMotion: vertices must be [T >= 2, 2, {NUM_JOINTS}, 3], got {list(v.shape)}")
        T = v.shape[0]
        arrays = {
            "heading": (T, 2), "root_height": (T, 2), "root_up": (T, 2), "lengths": (2,), "fall_height": (2,), "valid": (T,),
        }
        set_ = object.__setattr__
        set_(self, "vertices", v)
        for name, shape in arrays.items():
            a = np.asarray(getattr(self, name), dtype=bool if name == "valid" else np.float64)
            if a.shape != shape:
                raise BuddyError(f"PairMotion: {name} must be {list(shape)}, got {list(a.shape)}")
            set_(self, name, a)
        if self.end_effector_gap is not None:
            gap = np.asarray(self.end_effector_gap, dtype=np.float64)
            if gap.shape != (T, len(END_EFFECTORS), len(END_EFFECTORS)):
                n = len(END_EFFECTORS)
                raise BuddyError(f"PairMotion: end_effector_gap must be {[T, n, n]}, got {list(gap.shape)}")
            set_(self, "end_effector_gap", gap)
        if not np.all(self.lengths > 0):
            raise BuddyError(f"PairMotion: body lengths must be positive, got {self.lengths.tolist()}")

    @property
    def num_frames(self) -> int:
        return int(self.vertices.shape[0])

    def frames(self, start: int, stop: int) -> PairMotion:
        """The frames ``start:stop`` of this motion."""
        s = slice(start, stop)
        gap = None if self.end_effector_gap is None else self.end_effector_gap[s]
        return PairMotion(
            self.vertices[s], self.heading[s], self.lengths, self.root_height[s], self.root_up[s], self.fall_height, self.valid[s], gap
        )


def demonstration_motion(positions: np.ndarray, config: SemanticConfig = SemanticConfig()) -> PairMotion:
    """The demonstration [T, 2, 22, 3] as a ``PairMotion``: L from each demonstrator's bones, the
    heading from hips and shoulders, the pelvis as root with the trunk (pelvis to neck) as its up
    axis, fallen below ``demonstrator_fall_fraction * L``."""
    from buddy_warp.retarget import human_morphology_length

    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 4 or p.shape[1:] != (2, NUM_JOINTS, 3):
        raise BuddyError(f"demonstration positions must be [T, 2, {NUM_JOINTS}, 3], got {list(p.shape)}")
    lengths = np.array([human_morphology_length(p[:, a]) for a in range(2)])
    trunk = p[:, :, _NECK] - p[:, :, _PELVIS]
    up = trunk[..., 2] / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-9)
    return PairMotion(
        vertices=p,
        heading=person_heading(p),
        lengths=lengths,
        root_height=p[:, :, _PELVIS, 2],
        root_up=up,
        fall_height=config.demonstrator_fall_fraction * lengths,
        valid=np.ones(p.shape[0], dtype=bool),
    )


def agent_motion(
    vertices: np.ndarray,
    root_q: np.ndarray,
    lengths: Sequence[float],
    fall_height: Sequence[float],
    neutral_yaw: Sequence[float] = (0.0, 0.0),
    valid: np.ndarray | None = None,
    end_effector_gap: np.ndarray | None = None,
) -> PairMotion:
    """A simulated pair as a ``PairMotion``: vertices [T, 2, 22, 3], each agent's root body transform
    root_q [T, 2, 7] (position, quaternion xyzw), its morphology length and fall height [2], and the
    yaw of its neutral root rotation [2] (so that the heading is 0 where the body faces +X as a
    demonstrator does); valid [T] (default all); the end effectors' surface distances [T, 5, 5]
    (``buddy_warp.touch``; None: touch by the joint-distance rule)."""
    q = np.asarray(root_q, dtype=np.float64)
    x, y = q[..., 3], q[..., 4]
    up = 1.0 - 2.0 * (x * x + y * y)  # z of the rotated unit z axis
    T = q.shape[0]
    return PairMotion(
        vertices=vertices,
        heading=yaw_of(q[..., 3:7]) - np.asarray(neutral_yaw, dtype=np.float64),
        lengths=np.asarray(lengths, dtype=np.float64),
        root_height=q[..., 2],
        root_up=up,
        fall_height=np.asarray(fall_height, dtype=np.float64),
        valid=np.ones(T, dtype=bool) if valid is None else valid,
        end_effector_gap=end_effector_gap,
    )


def graph_edges(edge_index: np.ndarray) -> np.ndarray:
    """Every distinct edge a graph uses over the clip: edge_index [T, k, 2] -> [E, 2] (joint of
    member 0, joint of member 1), sorted."""
    return np.unique(np.asarray(edge_index, dtype=np.int64).reshape(-1, 2), axis=0)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _contact_distance(motion: PairMotion, config: SemanticConfig) -> float:
    """The distance (m) below which two end effectors of this pair touch: between surfaces where the
    motion has them, else between joints."""
    if motion.end_effector_gap is not None:
        return config.touch_gap
    return config.contact_radius * float(motion.lengths.mean()) / SMPL_LENGTH


def _end_effector_distances(motion: PairMotion) -> np.ndarray:
    """[T, 5, 5] distance (m) from end effector i of member 0 to end effector j of member 1: between
    their surfaces where the motion has them, else between their joints."""
    if motion.end_effector_gap is not None:
        return motion.end_effector_gap
    v = motion.vertices
    ee0, ee1 = v[:, 0, END_EFFECTOR_JOINTS], v[:, 1, END_EFFECTOR_JOINTS]
    return np.linalg.norm(ee0[:, :, None] - ee1[:, None], axis=-1)


def _touching(motion: PairMotion, config: SemanticConfig) -> np.ndarray:
    """[T, 5, 5] bool: end effector i of member 0 within the contact distance of end effector j of member 1."""
    return _end_effector_distances(motion) < _contact_distance(motion, config)


def contact_gap(reference: PairMotion, agents: PairMotion, config: SemanticConfig = SemanticConfig()) -> float | None:
    """The median, over the frames where the demonstration touches and the agents are valid, of the
    agents' distance (m) between the nearest of the end-effector pairs the demonstration has touching
    in that frame; None where there is no such frame."""
    demo_touch = _touching(reference, config)
    frames = demo_touch.any(axis=(1, 2)) & agents.valid & reference.valid
    if not frames.any():
        return None
    dist = np.where(demo_touch, _end_effector_distances(agents), np.inf)[frames]
    return float(np.median(dist.min(axis=(1, 2))))


def contact_height(
    motion: PairMotion, config: SemanticConfig = SemanticConfig(), valid: np.ndarray | None = None
) -> float | None:
    """Where the two members' hands meet: the mean height (m) of the midpoint of the closest pair
    of hands (a wrist of member 0 and one of member 1) over the frames where that pair is within
    the contact distance and ``valid`` [T] holds (default ``motion.valid``); None where they never
    meet."""
    v = motion.vertices
    hands0, hands1 = v[:, 0, _HANDS], v[:, 1, _HANDS]  # [T, 2, 3] each
    dist = _end_effector_distances(motion)[:, _EE_HANDS][:, :, _EE_HANDS].reshape(len(v), -1)  # [T, 4]
    closest = dist.argmin(axis=1)
    t = np.arange(len(v))
    meet = (dist[t, closest] < _contact_distance(motion, config)) & (motion.valid if valid is None else valid)
    if not meet.any():
        return None
    i, j = np.divmod(closest[meet], 2)
    return float((0.5 * (hands0[t[meet], i, 2] + hands1[t[meet], j, 2])).mean())


def _roots(motion: PairMotion) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal root distance / L_pair [T] and the bearing of root 1 from root 0 [T] (rad)."""
    d = motion.vertices[:, 1, _PELVIS, :2] - motion.vertices[:, 0, _PELVIS, :2]
    return np.linalg.norm(d, axis=-1) / motion.lengths.mean(), np.arctan2(d[:, 1], d[:, 0])


def edge_signals(motion: PairMotion, edges: np.ndarray) -> np.ndarray:
    """Edge lengths / L_pair [T, E] of ``edges`` [E, 2] (joint of member 0, joint of member 1)."""
    v = motion.vertices
    return np.linalg.norm(v[:, 1, edges[:, 1]] - v[:, 0, edges[:, 0]], axis=-1) / motion.lengths.mean()


def signal_agreement(reference: np.ndarray, signal: np.ndarray) -> tuple[float, float]:
    """(correlation, concordance) of ``signal`` with ``reference`` [n, E], each edge (column)
    centred: Pearson's correlation, and the concordance 2 cov / (var_s + var_r), which also asks
    for the reference's amplitude (a pair that barely moves scores near 0 however its jitter lines
    up). Both 0 where a signal does not vary."""
    r = reference - reference.mean(axis=0)
    s = signal - signal.mean(axis=0)
    rr, ss, rs = float((r * r).sum()), float((s * s).sum()), float((r * s).sum())
    correlation = rs / math.sqrt(rr * ss) if rr * ss > 1e-24 else 0.0
    concordance = 2.0 * rs / (rr + ss) if rr + ss > 1e-12 else 0.0
    return correlation, concordance


def best_lag(
    reference: np.ndarray, signal: np.ndarray, valid: np.ndarray, max_lag: int, min_overlap: int
) -> tuple[int, float, float]:
    """The lag in frames (|lag| <= ``max_lag``) at which ``signal`` [T, E] at frame t + lag agrees
    best (highest concordance, ``signal_agreement``) with ``reference`` [T, E] at t, over the pairs
    where ``valid`` [T] holds at t + lag and at least ``min_overlap`` pairs remain; returns (lag,
    correlation, concordance) there. Ties go to the smaller |lag|; no lag with enough pairs gives
    (0, 0.0, 0.0)."""
    T = reference.shape[0]
    best = (0, 0.0, -math.inf)
    for lag in sorted(range(-max_lag, max_lag + 1), key=lambda k: (abs(k), k)):
        t = np.arange(max(0, -lag), min(T, T - lag))
        t = t[valid[t + lag]]
        if len(t) < max(min_overlap, 2):
            continue
        correlation, concordance = signal_agreement(reference[t], signal[t + lag])
        if concordance > best[2] + 1e-12:
            best = (lag, correlation, concordance)
    return best if best[2] > -math.inf else (0, 0.0, 0.0)


def _mean_or_none(x: np.ndarray) -> float | None:
    return float(x.mean()) if x.size else None


def interaction_measures(
    reference: PairMotion, agents: PairMotion, edges: np.ndarray, fps: float, config: SemanticConfig = SemanticConfig()
) -> dict[str, float | int | bool | None]:
    """The agents' measures against the demonstration (module docstring), both over the same T frames.

    edges: [E, 2] the graph's edges (``graph_edges``); fps: frames per second of both motions.
    Returns contact_recall, false_contact, contact_fraction, contact_height, contact_gap, contact_distance,
    distance_error_mean/_rms/_max, heading_error_mean/_max (rad), swept_angle, swept_angle_demo (rad), bearing_error_mean (rad),
    lag_frames, lag_s, correlation, concordance, correlation_at_zero, fell, fall_frame, upright_fraction,
    valid_fraction, frames.
    """
    T = reference.num_frames
    if agents.num_frames != T:
        raise BuddyError(f"interaction_measures: the agents hold {agents.num_frames} frames, the demonstration {T}")
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    valid = agents.valid & reference.valid
    out: dict[str, float | int | bool | None] = {"frames": T, "valid_fraction": float(valid.mean())}

    demo_touch = _touching(reference, config)
    agent_touch = _touching(agents, config) & valid[:, None, None]
    demo_frames = demo_touch.any(axis=(1, 2))
    agent_frames = agent_touch.any(axis=(1, 2))
    matched = (demo_touch & agent_touch).any(axis=(1, 2))
    out["contact_recall"] = float(matched[demo_frames].mean()) if demo_frames.any() else None
    out["false_contact"] = float((~demo_frames[agent_frames]).mean()) if agent_frames.any() else None
    out["contact_fraction"] = float(agent_frames.mean())
    out["contact_height"] = contact_height(agents, config, valid)
    out["contact_gap"] = contact_gap(reference, agents, config)
    out["contact_distance"] = _contact_distance(agents, config)

    d_ref, bearing_ref = _roots(reference)
    d_agent, bearing_agent = _roots(agents)
    dist_error = np.abs(d_agent - d_ref)[valid]
    rel_ref = _wrap(reference.heading[:, 1] - reference.heading[:, 0])
    rel_agent = _wrap(agents.heading[:, 1] - agents.heading[:, 0])
    heading_error = np.abs(_wrap(rel_agent - rel_ref))[valid]
    out["distance_error_mean"] = _mean_or_none(dist_error)
    out["distance_error_rms"] = float(np.sqrt((dist_error**2).mean())) if dist_error.size else None
    out["distance_error_max"] = float(dist_error.max()) if dist_error.size else None
    out["heading_error_mean"] = _mean_or_none(heading_error)
    out["heading_error_max"] = float(heading_error.max()) if heading_error.size else None

    swept_ref = np.unwrap(bearing_ref) - bearing_ref[0]
    frames = np.flatnonzero(valid)
    if frames.size:
        swept_agent = np.unwrap(bearing_agent[frames]) - bearing_agent[frames[0]]
        out["swept_angle"] = float(swept_agent[-1])
        out["bearing_error_mean"] = float(np.abs(swept_agent - (swept_ref[frames] - swept_ref[frames[0]])).mean())
    else:
        out["swept_angle"] = out["bearing_error_mean"] = None
    out["swept_angle_demo"] = float(swept_ref[-1])

    if edges.size and frames.size:
        sig_ref, sig_agent = edge_signals(reference, edges), edge_signals(agents, edges)
        max_lag = int(round(config.max_lag_s * fps))
        min_overlap = int(math.ceil(config.min_overlap * frames.size))
        lag, correlation, concordance = best_lag(sig_ref, sig_agent, valid, max_lag, min_overlap)
        out["lag_frames"], out["lag_s"] = lag, lag / fps
        out["correlation"], out["concordance"] = correlation, concordance
        out["correlation_at_zero"] = signal_agreement(sig_ref[frames], sig_agent[frames])[0]
    else:
        for key in ("lag_frames", "lag_s", "correlation", "concordance", "correlation_at_zero"):
            out[key] = None

    standing = agents.root_height >= agents.fall_height  # [T, 2]
    down = ~(standing.all(axis=1) & agents.valid)
    upright = standing & (agents.root_up >= math.cos(math.radians(config.max_tilt_deg))) & agents.valid[:, None]
    out["fell"] = bool(down.any())
    out["fall_frame"] = int(np.argmax(down)) if down.any() else None
    out["upright_fraction"] = float(upright.mean())
    return out


def aggregate(measures: Sequence[dict]) -> dict[str, float | int | None]:
    """The mean of each measure over episodes (``fell`` becomes the fraction of episodes that fell;
    ``fall_frame`` is left out); a measure undefined in every episode is None. Adds ``episodes``."""
    out: dict[str, float | int | None] = {"episodes": len(measures)}
    keys = [k for k in (measures[0] if measures else {}) if k != "fall_frame"]
    for key in keys:
        values = [float(m[key]) for m in measures if m.get(key) is not None]
        out[key] = float(np.mean(values)) if values else None
    return out
