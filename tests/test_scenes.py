"""The built-in scenes: every clip of the library is a plausible two-person demonstration.

Each property is measured here from the joint positions alone (bone lengths, heights, finite
differences, distances), never compared to stored output of the generator.
"""

from __future__ import annotations

import numpy as np
import pytest

import scenes
from buddy_warp.errors import BuddyError
from buddy_warp.skeleton import BONES, JOINT_INDEX, REST_OFFSETS

J = JOINT_INDEX
FEET = [J["l_ankle"], J["r_ankle"], J["l_foot"], J["r_foot"]]
TOES = [J["l_foot"], J["r_foot"]]
WRISTS = [J["l_wrist"], J["r_wrist"]]


@pytest.fixture(scope="module")
def clips() -> dict[tuple[str, int], np.ndarray]:
    return {(scene, seed): scenes.generate(scene, seed) for scene, seed in scenes.library()}


def _of(clips, scene):
    return [(key, clip) for key, clip in clips.items() if key[0] == scene]


def _longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for hit in mask:
        run = run + 1 if hit else 0
        best = max(best, run)
    return best


def _onsets(mask: np.ndarray) -> int:
    """Number of separate runs of True in a boolean series."""
    return int(mask[0]) + int(np.sum(mask[1:] & ~mask[:-1]))


def _pumps(z: np.ndarray, fps: float, prominence: float = 0.05) -> int:
    """Peaks of a height series that rise ``prominence`` above the lowest point within 0.5 s each side."""
    w = int(0.5 * fps)
    count = 0
    for i in range(1, len(z) - 1):
        if z[i] >= z[i - 1] and z[i] > z[i + 1]:
            if z[i] - z[max(0, i - w) : i].min() > prominence and z[i] - z[i + 1 : i + 1 + w].min() > prominence:
                count += 1
    return count


def test_library_offers_at_least_25_distinct_clips_of_every_scene():
    variants = scenes.library()
    assert len(variants) >= 25 and len(set(variants)) == len(variants)
    assert {scene for scene, _ in variants} == set(scenes.SCENE_NAMES)
    assert set(scenes.SCENE_NAMES) >= {"circling", "handshake", "sparring", "dancing", "rock_paper_scissors"}


def test_clips_last_10_to_20_seconds_at_30_fps(clips):
    for key, clip in clips.items():
        assert clip.fps == 30.0, key
        assert 10.0 <= clip.duration <= 20.0, (key, clip.duration)
        assert clip.scene == key[0] and clip.meta["seed"] == key[1]


def test_bones_are_rigid_and_match_the_scaled_rest_skeleton(clips):
    rest = np.linalg.norm(REST_OFFSETS[BONES[:, 1]], axis=-1)
    for key, clip in clips.items():
        p = clip.positions.astype(np.float64)
        lengths = np.linalg.norm(p[:, :, BONES[:, 1]] - p[:, :, BONES[:, 0]], axis=-1)
        for person in range(2):
            scale = clip.meta["scale"][person]
            np.testing.assert_allclose(lengths[:, person], np.broadcast_to(rest * scale, lengths[:, person].shape), rtol=1e-3, err_msg=str(key))


def test_people_differ_in_size_across_seeds(clips):
    for scene in scenes.SCENE_NAMES:
        scales = {round(s, 4) for (_, clip) in _of(clips, scene) for s in clip.meta["scale"]}
        assert len(scales) >= 4, scene


def test_feet_stay_above_the_floor_and_one_touches_it_every_frame(clips):
    for key, clip in clips.items():
        p = clip.positions
        assert p[..., 2].min() >= -0.02, key
        lowest_toe = p[:, :, TOES, 2].min(axis=2)
        assert lowest_toe.max() < 0.05, (key, lowest_toe.max())


def test_planted_feet_do_not_slide(clips):
    for key, clip in clips.items():
        toes = clip.positions[:, :, TOES].astype(np.float64)
        planted = (toes[1:, ..., 2] < 0.012) & (toes[:-1, ..., 2] < 0.012)
        slide = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * clip.fps
        assert planted.mean() > 0.3, key
        assert slide[planted].max() < 0.05, (key, slide[planted].max())


def test_no_joint_moves_faster_than_12_m_per_s(clips):
    for key, clip in clips.items():
        speed = np.linalg.norm(np.diff(clip.positions.astype(np.float64), axis=0), axis=-1) * clip.fps
        assert speed.max() <= 12.0, (key, speed.max())


def test_pelvises_never_closer_than_30_cm(clips):
    for key, clip in clips.items():
        d = np.linalg.norm(clip.positions[:, 0, 0] - clip.positions[:, 1, 0], axis=-1)
        assert d.min() >= 0.3, (key, d.min())


def test_people_face_each_other_at_the_start(clips):
    for key, clip in clips.items():
        p = clip.positions[0].astype(np.float64)
        for me in range(2):
            across = p[me, J["l_hip"]] - p[me, J["r_hip"]] + p[me, J["l_shoulder"]] - p[me, J["r_shoulder"]]
            forward = np.array([across[1], -across[0]]) / np.linalg.norm(across[:2])
            to_other = p[1 - me, 0, :2] - p[me, 0, :2]
            assert forward @ to_other / np.linalg.norm(to_other) > 0.5, key


def test_handshake_right_hands_meet_for_a_second(clips):
    for key, clip in _of(clips, "handshake"):
        p = clip.positions
        d = np.linalg.norm(p[:, 0, J["r_wrist"]] - p[:, 1, J["r_wrist"]], axis=-1)
        assert _longest_run(d < 0.15) >= clip.fps, (key, _longest_run(d < 0.15))
        assert d[0] > 0.8, key  # they walk up to each other first


def test_circling_hands_joined_half_the_time_while_sweeping_one_and_a_half_turns_around_the_centre(clips):
    for key, clip in _of(clips, "circling"):
        p = clip.positions.astype(np.float64)
        d = np.min([np.linalg.norm(p[:, 0, a] - p[:, 1, b], axis=-1) for a in WRISTS for b in WRISTS], axis=0)
        joined = d < 0.15
        assert joined.mean() >= 0.5, (key, joined.mean())
        line = p[:, 1, 0, :2] - p[:, 0, 0, :2]
        angle = np.unwrap(np.arctan2(line[:, 1], line[:, 0]))
        assert abs(angle[-1] - angle[0]) >= 1.5 * np.pi, (key, abs(angle[-1] - angle[0]) / np.pi)
        # Both walk: each pelvis covers ground while the hands are joined.
        for person in range(2):
            path = np.linalg.norm(np.diff(p[joined, person, 0, :2], axis=0), axis=-1).sum()
            assert path > 1.0, (key, person, path)


def test_sparring_each_person_strikes_at_least_once_three_strikes_in_all(clips):
    for key, clip in _of(clips, "sparring"):
        p = clip.positions.astype(np.float64)
        total = 0
        for attacker in range(2):
            d = np.min(
                [np.linalg.norm(p[:, attacker, w] - p[:, 1 - attacker, target], axis=-1) for w in WRISTS for target in (J["head"], J["spine3"])],
                axis=0,
            )
            strikes = _onsets(d < 0.35)
            assert strikes >= 1, (key, attacker)
            total += strikes
        assert total >= 3, (key, total)


def test_sparring_defenders_dodge_and_keep_guards_up(clips):
    for key, clip in _of(clips, "sparring"):
        p = clip.positions.astype(np.float64)
        for person in range(2):
            head = p[:, person, J["head"]]
            moved = np.linalg.norm(head - head.mean(axis=0), axis=-1)
            # Dodges: the head leaves its average position by a clear margin at times.
            assert moved.max() > 0.15, key
            # Guards: most of the time both wrists are above the chest.
            guard = (p[:, person, WRISTS, 2] > p[:, person, None, J["spine3"], 2]).all(axis=1)
            assert guard.mean() > 0.6, (key, guard.mean())


def test_rock_paper_scissors_right_fists_pump_three_times_and_hands_meet_within_60_cm(clips):
    for key, clip in _of(clips, "rock_paper_scissors"):
        p = clip.positions.astype(np.float64)
        for person in range(2):
            assert _pumps(p[:, person, J["r_wrist"], 2], clip.fps) >= 3, (key, person)
        d = np.linalg.norm(p[:, 0, J["r_wrist"]] - p[:, 1, J["r_wrist"]], axis=-1)
        assert d.min() < 0.6, (key, d.min())


def test_dancing_both_wrists_go_above_the_head_and_each_dancer_travels_a_metre(clips):
    for key, clip in _of(clips, "dancing"):
        p = clip.positions.astype(np.float64)
        for person in range(2):
            up = (p[:, person, WRISTS, 2] > p[:, person, None, J["head"], 2]).all(axis=1)
            assert up.any(), (key, person)
            travel = np.linalg.norm(p[:, person, 0, :2] - p[0, person, 0, :2], axis=-1).max()
            assert travel >= 1.0, (key, person, travel)


def test_same_seed_gives_the_same_clip_bit_for_bit(clips):
    for scene in scenes.SCENE_NAMES:
        again = scenes.generate(scene, 1)
        assert np.array_equal(again.positions, clips[(scene, 1)].positions)
        assert again.meta == clips[(scene, 1)].meta


def test_seeds_change_people_and_timing(clips):
    for scene in scenes.SCENE_NAMES:
        a, b = clips[(scene, 0)], clips[(scene, 1)]
        assert a.meta["scale"] != b.meta["scale"]
        if a.num_frames == b.num_frames:
            assert np.abs(a.positions - b.positions).max() > 0.05
        else:
            assert a.num_frames != b.num_frames


def test_metadata_records_seed_scales_and_handedness(clips):
    for key, clip in clips.items():
        meta = clip.meta
        assert meta["seed"] == key[1]
        assert len(meta["scale"]) == 2 and all(0.8 < s < 1.2 for s in meta["scale"])
        assert all(h in ("left", "right") for h in meta["handedness"])
    handed = {h for _, clip in clips.items() for h in clip.meta["handedness"]}
    assert handed == {"left", "right"}


def test_default_agents_of_each_scene():
    assert scenes.default_agents("circling") == ("stretch", "stretch")
    assert scenes.default_agents("handshake") == ("stretch", "stretch")
    assert scenes.default_agents("sparring") == ("humanoid", "humanoid")
    assert scenes.default_agents("dancing") == ("humanoid", "child")
    assert scenes.default_agents("rock_paper_scissors") == ("go2ar", "go2ar")


def test_unknown_scene_is_refused_with_the_known_names():
    for call in (lambda: scenes.generate("tango"), lambda: scenes.default_agents("tango")):
        with pytest.raises(scenes.UnknownSceneError) as info:
            call()
        assert isinstance(info.value, BuddyError)
        assert "tango" in str(info.value) and all(name in str(info.value) for name in scenes.SCENE_NAMES)


def test_negative_seed_is_refused():
    with pytest.raises(BuddyError, match="seed"):
        scenes.generate("handshake", -1)
