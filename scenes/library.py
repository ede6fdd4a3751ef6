"""The built-in two-person scenes: seeded, deterministic procedural demonstrations.

Each scene function takes a random generator and returns (positions [T, 2, 22, 3], meta). People
are sampled per seed (body scale, handedness), then scripted with smooth timing curves: a root
path the stepping gait follows, torso angles, and hand targets solved by arm IK (often the
partner's hand, head or chest). Person 1 starts on the -X side facing +X, person 2 faces person 1.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scenes.motion import (
    FPS,
    LEFT,
    RIGHT,
    SIDE_SIGN,
    Body,
    Stance,
    Trunk,
    build_trunk,
    bump,
    finish_pose,
    minimum_jerk,
    pulse,
    ramp,
    smooth_noise,
)


def _people(rng: np.random.Generator, scale_range: tuple[float, float] = (0.9, 1.08)) -> tuple[list[Body], list[str]]:
    bodies = [Body(scale=float(rng.uniform(*scale_range))) for _ in range(2)]
    handed = ["left" if rng.random() < 0.25 else "right" for _ in range(2)]
    return bodies, handed


def _time(duration: float) -> np.ndarray:
    return np.arange(int(round(duration * FPS)) + 1) / FPS


def _unit(angle: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _face_to_face(centre: np.ndarray, separation: np.ndarray, axis: np.ndarray):
    """Roots [2][T, 2] and headings [2][T] of two people facing each other across ``centre``.

    separation [T] (pelvis to pelvis), axis [T] (angle of the line from person 1 to person 2).
    """
    u = _unit(axis)
    half = (separation / 2)[:, None]
    return [centre - half * u, centre + half * u], [axis, axis + np.pi]


def _blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """a + w (b - a) with w [T] broadcast over the point axis."""
    return a + w[:, None] * (b - a)


def _meeting(trunks: list[Trunk], sides: tuple[int, int], drop: float) -> np.ndarray:
    """The point [T, 3] two hands meet: midway between the two shoulders, ``drop`` metres lower."""
    m = 0.5 * (trunks[0].shoulder(sides[0]) + trunks[1].shoulder(sides[1]))
    m[:, 2] -= drop
    return m


def _grip(meeting: np.ndarray, shoulder: np.ndarray, half_gap: float) -> np.ndarray:
    """A hand target [T, 3] ``half_gap`` from the meeting point toward the hand's own shoulder."""
    toward = shoulder - meeting
    toward[:, 2] = 0.0
    return meeting + half_gap * toward / np.maximum(np.linalg.norm(toward, axis=-1, keepdims=True), 1e-9)


def _finish(trunks: list[Trunk], hands: list[list[np.ndarray]], poles=None) -> np.ndarray:
    out = [finish_pose(tr, np.stack(h, axis=1), None if poles is None else poles[i]) for i, (tr, h) in enumerate(zip(trunks, hands))]
    return np.stack(out, axis=1)


def _base_meta(bodies: list[Body], handed: list[str]) -> dict:
    return {"scale": [b.scale for b in bodies], "handedness": handed, "fps": FPS}


# ----------------------------------------------------------------------------- handshake


def handshake(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Walk up to each other, shake right hands (a few pumps), let go, step back."""
    bodies, handed = _people(rng)
    s_mean = 0.5 * (bodies[0].scale + bodies[1].scale)
    duration = rng.uniform(10.5, 13.0)
    t = _time(duration)
    start_gap, meet_gap, end_gap = rng.uniform(2.2, 2.7), rng.uniform(0.58, 0.64) * s_mean, rng.uniform(1.0, 1.3)
    walk0 = rng.uniform(0.5, 1.0)
    walk_time = rng.uniform(2.6, 3.0)
    arrive = walk0 + walk_time
    reach0 = arrive - rng.uniform(0.1, 0.5)
    reach_time = rng.uniform(0.7, 0.9)
    shake_time = rng.uniform(2.2, 3.2)
    release = reach0 + reach_time + shake_time
    back0 = release + rng.uniform(0.4, 0.8)
    gap = start_gap + (meet_gap - start_gap) * ramp(t, walk0, arrive) + (end_gap - meet_gap) * ramp(t, back0, back0 + 1.8)
    axis = np.full_like(t, rng.uniform(-0.3, 0.3))
    roots, yaws = _face_to_face(rng.uniform(-0.3, 0.3, 2), gap, axis)

    engaged = pulse(t, reach0, reach_time, shake_time, 0.8)
    trunks = [
        build_trunk(t, bodies[i], roots[i], yaws[i], pitch=0.12 * engaged, twist=0.2 * engaged, head_pitch=0.12 * engaged + smooth_noise(rng, t, 0.04, 3.0))
        for i in range(2)
    ]
    meet = _meeting(trunks, (RIGHT, RIGHT), 0.30 * s_mean)
    freq, amp = rng.uniform(2.0, 3.0), rng.uniform(0.03, 0.05)
    meet[:, 2] += amp * np.sin(2 * np.pi * freq * (t - reach0 - reach_time)) * pulse(t, reach0 + reach_time, 0.3, shake_time - 0.6, 0.3)
    # Some people cover the joined hands with their left hand: a warm, two-handed shake.
    two_handed = [bool(rng.random() < 0.3) for _ in range(2)]
    cover = pulse(t, reach0 + reach_time, 0.6, shake_time - 1.0, 0.6)
    hands = []
    for i in range(2):
        grip = _grip(meet, trunks[i].shoulder(RIGHT), 0.035)
        left = trunks[i].idle_hand(LEFT)
        if two_handed[i]:
            left = _blend(left, _grip(meet, trunks[i].shoulder(RIGHT), 0.06) + np.array([0.0, 0.0, 0.06]), cover)
        hands.append([left, _blend(trunks[i].idle_hand(RIGHT), grip, engaged)])
    meta = _base_meta(bodies, handed) | {"shake": [float(reach0 + reach_time), float(release)], "pump_hz": float(freq), "two_handed": two_handed}
    return _finish(trunks, hands), meta


# ----------------------------------------------------------------------------- circling


def circling(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Step in, join both hands, walk around the shared centre, let go and step apart."""
    bodies, handed = _people(rng)
    s_mean = 0.5 * (bodies[0].scale + bodies[1].scale)
    duration = rng.uniform(14.0, 18.0)
    t = _time(duration)
    start_gap, hold_gap = rng.uniform(1.4, 1.8), rng.uniform(0.6, 0.64) * s_mean
    approach = rng.uniform(0.3, 0.8)
    join = approach + 1.8
    circle0 = join + 1.0
    circle1 = duration - rng.uniform(2.6, 3.2)
    sweep = rng.uniform(1.7, 2.3) * np.pi
    direction = 1.0 if handed[0] == "right" else -1.0
    # Angular speed ramps in and out smoothly; its integral is the sweep.
    rate = ramp(t, circle0, circle0 + 1.5) * (1.0 - ramp(t, circle1 - 1.5, circle1))
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) / FPS)])
    axis = rng.uniform(-np.pi, np.pi) + direction * sweep * angle / angle[-1]
    release = circle1 + 0.3
    gap = start_gap + (hold_gap - start_gap) * ramp(t, approach, join) + (1.0 - hold_gap) * ramp(t, release + 0.5, release + 2.0)
    roots, yaws = _face_to_face(rng.uniform(-0.2, 0.2, 2), gap, axis)
    held = pulse(t, join - 0.4, 0.9, release - join - 0.5, 0.8)
    stance = Stance(step_time=0.42, swing_time=0.33)
    trunks = [
        build_trunk(t, bodies[i], roots[i], yaws[i], stance=stance, pitch=0.1 * held, head_pitch=smooth_noise(rng, t, 0.05, 3.0))
        for i in range(2)
    ]
    hands: list[list[np.ndarray]] = [[None, None], [None, None]]  # type: ignore[list-item]
    for own, other in ((RIGHT, LEFT), (LEFT, RIGHT)):
        meet = _meeting(trunks, (own, other), 0.30 * s_mean)
        for i, side in ((0, own), (1, other)):
            grip = _grip(meet, trunks[i].shoulder(side), 0.03)
            hands[i][side] = _blend(trunks[i].idle_hand(side), grip, held)
    meta = _base_meta(bodies, handed) | {"sweep_rad": float(sweep), "direction": direction, "hands_joined": [float(join), float(release)]}
    return _finish(trunks, hands), meta


# ----------------------------------------------------------------------------- sparring


def sparring(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Fighting stances, guards up, bouncing footwork; alternating jabs, crosses and body shots
    answered by slips, lean-backs, ducks and blocks."""
    bodies, handed = _people(rng)
    duration = rng.uniform(12.0, 16.0)
    t = _time(duration)
    # Orthodox (right-handed) fighters lead with the left foot and hand; southpaws the other way.
    lead = [LEFT if h == "right" else RIGHT for h in handed]
    base_gap = rng.uniform(0.98, 1.06)

    # Strike schedule: each person at least twice, never the same person three times in a row.
    strikes = []
    when = rng.uniform(1.2, 1.8)
    attackers: list[int] = []
    while when < duration - 1.6:
        if len(attackers) >= 2 and attackers[-1] == attackers[-2]:
            who = 1 - attackers[-1]
        else:
            who = int(rng.integers(2))
        attackers.append(who)
        when += rng.uniform(1.2, 1.9)
    for k in (0, 1):
        if attackers.count(k) < 2:
            attackers[-1 - attackers[::-1].index(1 - k)] = k
    when = rng.uniform(1.2, 1.8)
    for who in attackers:
        kind = rng.choice(["jab", "cross", "body"])
        defence = rng.choice(["slip", "lean", "duck", "block"])
        strikes.append({"time": float(when), "attacker": who, "kind": str(kind), "defence": str(defence)})
        when += rng.uniform(1.2, 1.9)

    lunge = [np.zeros_like(t), np.zeros_like(t)]
    drift = base_gap + smooth_noise(rng, t, 0.08, 4.0)
    pitch = [np.full_like(t, 0.1), np.full_like(t, 0.1)]
    roll = [np.zeros_like(t), np.zeros_like(t)]
    twist = [np.zeros_like(t), np.zeros_like(t)]
    crouch = [0.03 + 0.012 * (1 - np.cos(2 * np.pi * rng.uniform(1.6, 2.0) * t)) for _ in range(2)]
    block = [np.zeros_like(t), np.zeros_like(t)]
    for st in strikes:
        a, d, t0 = st["attacker"], 1 - st["attacker"], st["time"]
        w = pulse(t, t0 - 0.15, 0.3, 0.1, 0.45)
        dodge = pulse(t, t0 - 0.1, 0.25, 0.15, 0.5)
        lunge[d] -= 0.04 * dodge
        # The attacker steps in far enough for its arm to reach: to a gap that suits its size.
        impact = int(round((t0 + 0.2) * FPS))
        before = drift[impact] - lunge[0][impact] - lunge[1][impact]
        lunge[a] += float(np.clip(before - 0.74 * bodies[a].scale, 0.08, 0.4)) * w
        pitch[a] += 0.05 * w
        if st["defence"] == "slip":
            roll[d] += rng.choice([-1.0, 1.0]) * 0.22 * dodge
            twist[d] += 0.2 * dodge
        elif st["defence"] == "lean":
            pitch[d] -= 0.18 * dodge
        elif st["defence"] == "duck":
            crouch[d] += 0.12 * dodge
            pitch[d] += 0.25 * dodge
        else:
            block[d] = np.maximum(block[d], dodge)
    gap = drift - lunge[0] - lunge[1]
    shift = smooth_noise(rng, t, 0.15, 5.0)
    centre = rng.uniform(-0.2, 0.2, 2)[None, :] + (0.5 * (lunge[0] - lunge[1]))[:, None] * np.array([1.0, 0.0]) + shift[:, None] * np.array([0.0, 1.0])
    axis = rng.uniform(-0.3, 0.3) + smooth_noise(rng, t, 0.4, 7.0)
    roots, facing = _face_to_face(centre, gap, axis)
    trunks = []
    for i in range(2):
        # A bladed stance: hips turned away from the lead side, the chest turned half way back.
        turn = -0.45 * SIDE_SIGN[lead[i]]
        stagger = [0.0, 0.0]
        stagger[lead[i]], stagger[1 - lead[i]] = 0.13, -0.17
        stance = Stance(width=0.15, forward=(stagger[0], stagger[1]), step_time=0.3, swing_time=0.24, lift=0.05, threshold=0.05)
        trunks.append(
            build_trunk(t, bodies[i], roots[i], facing[i] + turn, stance=stance, crouch=crouch[i], pitch=pitch[i], roll=roll[i], twist=-0.5 * turn + twist[i], head_pitch=0.15)
        )
    hands = [[None, None], [None, None]]
    for i in range(2):
        for side in (LEFT, RIGHT):
            local = np.array([0.30, -0.12, 0.10]) if side == lead[i] else np.array([0.20, -0.16, 0.14])
            guard = trunks[i].shoulder_point(side, np.broadcast_to(local, (len(t), 3)))
            face = trunks[i].chest_point(np.array([0.25, 0.06 * SIDE_SIGN[side], 0.30]))
            hands[i][side] = _blend(guard, face, block[i])
    for st in strikes:
        a, d, t0 = st["attacker"], 1 - st["attacker"], st["time"]
        side = lead[a] if st["kind"] == "jab" else 1 - lead[a]
        target = trunks[d].joint("head") if st["kind"] != "body" else trunks[d].joint("spine3")
        toward = trunks[a].shoulder(side) - target
        target = target + 0.08 * toward / np.linalg.norm(toward, axis=-1, keepdims=True)
        extend = pulse(t, t0, 0.16, 0.06, 0.28)
        hands[a][side] = _blend(hands[a][side], target, extend)
    meta = _base_meta(bodies, handed) | {"strikes": strikes, "lead": ["left" if s == LEFT else "right" for s in lead]}
    return _finish(trunks, hands), meta


# ----------------------------------------------------------------------------- rock paper scissors


def rock_paper_scissors(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Rounds of three pumps of the right fist and a throw toward the partner, then a reaction."""
    bodies, handed = _people(rng)
    rounds = int(rng.integers(3, 5))
    beat = rng.uniform(0.36, 0.46)
    t0 = rng.uniform(0.8, 1.4)
    round_time = 0.6 + 4 * beat + 1.4
    gaps = rng.uniform(0.5, 1.2, rounds)
    duration = float(np.clip(t0 + rounds * round_time + gaps.sum() + 0.5, 10.5, 19.5))
    t = _time(duration)
    gap = rng.uniform(0.95, 1.1) + smooth_noise(rng, t, 0.04, 5.0)
    roots, yaws = _face_to_face(rng.uniform(-0.2, 0.2, 2) + smooth_noise(rng, t, 0.05, 6.0)[:, None], gap, np.full_like(t, rng.uniform(-0.3, 0.3)))
    starts = t0 + np.cumsum(np.concatenate([[0.0], (round_time + gaps)[:-1]]))
    ready = np.zeros_like(t)
    pump = [np.zeros_like(t), np.zeros_like(t)]
    throw = np.zeros_like(t)
    nod = np.zeros_like(t)
    lag = rng.uniform(0.0, 0.06, 2)
    for r0 in starts:
        ready = np.maximum(ready, pulse(t, r0, 0.6, 4 * beat + 0.9, 0.6))
        for i in range(2):
            for k in range(3):
                pump[i] += bump((t - (r0 + 0.6 + k * beat + lag[i])) / beat)
            nod += 0.1 * bump((t - (r0 + 0.6)) / (3 * beat))
        throw = np.maximum(throw, pulse(t, r0 + 0.6 + 3 * beat, 0.6 * beat, 1.0, 0.5))
    trunks = [build_trunk(t, bodies[i], roots[i], yaws[i], pitch=0.08 * ready, head_pitch=0.15 * ready + nod) for i in range(2)]
    middle = 0.5 * (trunks[0].joint("pelvis") + trunks[1].joint("pelvis"))
    hands = []
    for i in range(2):
        fist = trunks[i].shoulder_point(RIGHT, np.broadcast_to(np.array([0.28, -0.08, -0.26]), (len(t), 3))).copy()
        fist[:, 2] += 0.14 * bodies[i].scale * pump[i]
        shot = middle + np.array([0.0, 0.0, 0.0])
        shot[:, 2] = trunks[i].shoulder(RIGHT)[:, 2] - 0.3 * bodies[i].scale
        toward = trunks[i].shoulder(RIGHT) - shot
        shot = shot + 0.12 * toward / np.linalg.norm(toward, axis=-1, keepdims=True)
        right = _blend(_blend(trunks[i].idle_hand(RIGHT), fist, ready), shot, throw)
        left_local = np.array([0.05, 0.16, -0.36]) if handed[i] == "right" else np.array([0.12, -0.05, -0.36])
        left = _blend(trunks[i].idle_hand(LEFT), trunks[i].shoulder_point(LEFT, np.broadcast_to(left_local, (len(t), 3))), ready)
        hands.append([left, right])
    shapes = [[str(rng.choice(["rock", "paper", "scissors"])) for _ in range(2)] for _ in range(rounds)]
    meta = _base_meta(bodies, handed) | {"rounds": rounds, "beat_s": float(beat), "throws": shapes}
    return _finish(trunks, hands), meta


# ----------------------------------------------------------------------------- dancing


def _dance_arms(trunk: Trunk, figure: str, t: np.ndarray, beat: float, phase: float, mirror: float) -> list[np.ndarray]:
    n = len(t)
    beat_wave = np.sin(2 * np.pi * (t - phase) / (2 * beat))
    if figure == "arms_up":
        hands = []
        for side in (LEFT, RIGHT):
            local = np.stack([np.full(n, 0.06), 0.12 + 0.06 * beat_wave * SIDE_SIGN[side], np.full(n, 0.44)], axis=-1)
            hands.append(trunk.shoulder_point(side, local))
        return hands
    if figure == "spin":
        return [trunk.shoulder_point(side, np.broadcast_to(np.array([0.08, 0.38, -0.18]), (n, 3))) for side in (LEFT, RIGHT)]
    if figure == "sway":
        hands = []
        for side in (LEFT, RIGHT):
            local = np.stack([0.28 + 0.04 * beat_wave, -0.05 + 0.12 * mirror * beat_wave * SIDE_SIGN[side], -0.16 + 0.08 * beat_wave * SIDE_SIGN[side]], axis=-1)
            hands.append(trunk.shoulder_point(side, local))
        return hands
    return [trunk.idle_hand(side, swing=0.9) for side in (LEFT, RIGHT)]


def dancing(rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """A partner dance to a beat: bounces and hip sway, swaying arms, both arms raised, spins, a
    side-step travel together and swapping places around each other."""
    bodies, handed = _people(rng)
    bpm = rng.uniform(96, 120)
    beat = 60.0 / bpm
    bar = 8 * beat
    travel = str(rng.choice(["side", "swap"]))
    fits = int(np.floor((19.0 - 1.5) / bar)) - 1
    # After a warm-up sway, the figures in a random order; the travel and the raised arms always fit.
    extra = [str(f) for f in rng.permutation(["spin", "swap" if travel == "side" else "side"])]
    must = [str(f) for f in rng.permutation([travel, "arms_up"])]
    body = list(must) + extra[: max(fits - 2, 0)]
    figures = ["sway"] + [body[k] for k in rng.permutation(len(body))]
    t0 = rng.uniform(0.5, 1.0)
    duration = t0 + bar * len(figures) + 1.0
    if duration < 10.0:
        figures.append("sway")
        duration += bar
    t = _time(duration)

    gap0 = rng.uniform(1.1, 1.25)
    side_shift = np.zeros_like(t)
    swap = np.zeros_like(t)
    yaw_extra = [np.zeros_like(t), np.zeros_like(t)]
    weights = {}
    direction = rng.choice([-1.0, 1.0])
    for k, fig in enumerate(figures):
        f0 = t0 + k * bar
        weights.setdefault(fig, np.zeros_like(t))
        weights[fig] = np.maximum(weights[fig], pulse(t, f0 - 0.75 * beat, 1.5 * beat, bar - 1.5 * beat, 1.5 * beat))
        if fig == "side":
            side_shift += direction * rng.uniform(1.1, 1.4) * (minimum_jerk((t - f0 - beat) / (bar - 2 * beat)) - 0.5)
            direction = -direction
        elif fig == "swap":
            swap += np.pi * minimum_jerk((t - f0 - beat) / (bar - 2 * beat))
        elif fig == "spin":
            for i in range(2):
                yaw_extra[i] += (1.0 if handed[i] == "right" else -1.0) * 2 * np.pi * minimum_jerk((t - f0 - beat) / (6 * beat))
    side_shift -= side_shift[0]
    base_axis = rng.uniform(-0.3, 0.3)
    axis = base_axis + swap
    gap = np.full_like(t, gap0)
    lateral = np.array([-np.sin(base_axis), np.cos(base_axis)])
    roots, facing = _face_to_face(side_shift[:, None] * lateral, gap, axis)
    bounce = 0.035 * (1 - np.cos(2 * np.pi * (t - t0) / beat)) / 2
    sway = 0.06 * np.sin(2 * np.pi * (t - t0) / (2 * beat))
    stance = Stance(step_time=beat, swing_time=0.8 * beat, threshold=0.04)
    trunks = [
        build_trunk(t, bodies[i], roots[i], facing[i] + yaw_extra[i], stance=stance, crouch=bounce, roll=sway * (1 if i == 0 else -1), twist=0.5 * sway, head_pitch=0.05)
        for i in range(2)
    ]
    hands = []
    for i in range(2):
        sides = [np.zeros((len(t), 3)), np.zeros((len(t), 3))]
        total = np.zeros_like(t)
        for fig, w in weights.items():
            arm = _dance_arms(trunks[i], fig, t, beat, t0, 1.0 if i == 0 else -1.0)
            for side in (LEFT, RIGHT):
                sides[side] += w[:, None] * arm[side]
            total += w
        rest = 1.0 - np.clip(total, 0, 1)
        for side in (LEFT, RIGHT):
            sides[side] = (sides[side] + rest[:, None] * trunks[i].idle_hand(side)) / np.maximum(total + rest, 1e-9)[:, None]
        hands.append(sides)
    meta = _base_meta(bodies, handed) | {"bpm": float(bpm), "figures": figures}
    return _finish(trunks, hands), meta


SCENES: dict[str, Callable[[np.random.Generator], tuple[np.ndarray, dict]]] = {
    "circling": circling,
    "handshake": handshake,
    "sparring": sparring,
    "dancing": dancing,
    "rock_paper_scissors": rock_paper_scissors,
}
