"""The synthetic world: labels agree with the pictures, occlusion is right, sequences are reproducible."""

import numpy as np
import pytest

from lanegraph.geometry.rigid_transform import invert_rigid, transform_points
from lanegraph.sim.ground_texture import GROUND_CLASSES
from lanegraph.sim.renderer import GROUND_ID
from lanegraph.sim.world import SynthConfig, SyntheticSequence

ROAD = {GROUND_CLASSES["asphalt"], GROUND_CLASSES["marking"]}


def _first_hit(origin: np.ndarray, target: np.ndarray, boxes) -> int | None:
    """Index of the box the segment origin→target enters first (exact slab/half-plane clipping), or None."""
    d = target - origin
    best, best_t = None, 1.0 - 1e-6
    for k, b in enumerate(boxes):
        t0, t1 = 0.0, best_t
        fp = b.footprint
        planes = []
        for i in range(len(fp)):
            e = fp[(i + 1) % len(fp)] - fp[i]
            n = np.array([e[1], -e[0], 0.0])  # outward for counter-clockwise footprints
            planes.append((n, n[:2] @ fp[i]))
        planes += [(np.array([0, 0, 1.0]), b.z1_m), (np.array([0, 0, -1.0]), -b.z0_m)]
        for n, off in planes:
            den, num = n @ d, off - n @ origin
            if abs(den) < 1e-12:
                if num < 0:
                    t0, t1 = 1, 0
                continue
            t = num / den
            if den < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
        if t0 < t1:
            best, best_t = k, t0
    return best


def _projected_labels(seq, pos):
    graph = seq.label(pos)
    pts = graph.sample_points(60).reshape(-1, 2)
    world = seq.ground_points_world(pos, pts)  # on the terrain (flat or rolling)
    world_from_cam = seq.true_world_from_cam(pos)  # the real camera, jitter included
    cam = transform_points(invert_rigid(world_from_cam), world)
    uvw = cam @ seq.camera.K.T
    uv = uvw[:, :2] / uvw[:, 2:3]
    ok = (cam[:, 2] > 2.0) & (uv[:, 0] >= 1) & (uv[:, 0] < seq.camera.width - 1) & (uv[:, 1] >= 1) & (uv[:, 1] < seq.camera.height - 1)
    return world[ok], np.round(uv[ok]).astype(int), world_from_cam[:3, 3]


def test_ground_truth_projects_onto_road_and_vehicles_hide_it():
    """GT centerlines, projected with each frame's true camera, fall on road pixels; where a vehicle
    stands between the camera and the lane (exact ray casting), the image shows that vehicle."""
    free_total = free_on_road = 0
    hidden_total = hidden_right_id = hidden_changed = 0
    for seed in range(12):
        seq = SyntheticSequence(seed)
        for pos in range(0, len(seq), 48):
            image, ids, classes = seq.render(pos, with_ids=True)
            world, uv, eye = _projected_labels(seq, pos)
            if not len(world):
                continue
            moving = seq.moving_boxes(pos)
            boxes = seq.renderer._visible_boxes(eye, seq.true_world_from_cam(pos), moving)  # everything drawn
            hits = [_first_hit(eye, w, boxes) for w in world]
            free = np.array([h is None for h in hits])
            at_ids = ids[uv[:, 1], uv[:, 0]]
            at_cls = classes[uv[:, 1], uv[:, 0]]
            free_total += int(free.sum())
            free_on_road += int(((at_ids[free] == GROUND_ID) & np.isin(at_cls[free], list(ROAD))).sum())
            vehicle_hits = [(k, h) for k, h in enumerate(hits) if h is not None and boxes[h].kind == "vehicle"]
            if vehicle_hits:
                bare = seq.renderer.render(seq.camera.K, seq.true_world_from_cam(pos), [], pos)[0]
                rows = np.array([k for k, _ in vehicle_hits])
                expected = np.array([boxes[h].group + 2 for _, h in vehicle_hits])
                hidden_total += len(rows)
                hidden_right_id += int((at_ids[rows] == expected).sum())
                moving_ids = {id(b) for b in moving}
                moving_rows = np.array([id(boxes[h]) in moving_ids for _, h in vehicle_hits])
                if moving_rows.any():
                    # The picture there is the vehicle, not the road behind it (compared with a render without traffic).
                    r = rows[moving_rows]
                    diff = np.abs(image[uv[r, 1], uv[r, 0]].astype(int) - bare[uv[r, 1], uv[r, 0]].astype(int)).sum(axis=1)
                    hidden_changed += int((diff > 12).sum())
        if hidden_total > 300 and seed >= 2:
            break
    print(f"on road {free_on_road}/{free_total}, hidden: right id {hidden_right_id}/{hidden_total}, changed {hidden_changed}")
    # Pixel rounding and anti-aliased silhouettes account for the last per cent.
    assert free_on_road / free_total > 0.97, (free_on_road, free_total)
    assert hidden_total > 300
    assert hidden_right_id / hidden_total > 0.95, (hidden_right_id, hidden_total)
    assert hidden_changed > 0.8 * 0.5 * hidden_total or hidden_changed > 100


def test_sequences_are_reproducible_and_seeds_differ():
    cfg = SynthConfig(width=320, height=180, duration_s=1.0)
    a, b, c = SyntheticSequence(5, cfg), SyntheticSequence(5, cfg), SyntheticSequence(6, cfg)
    np.testing.assert_array_equal(a.render(6), b.render(6))
    assert a.label(6).to_dict() == b.label(6).to_dict()
    assert not np.array_equal(a.render(6), c.render(6))


def test_camera_jitters_around_the_recorded_calibration():
    seq = SyntheticSequence(2, SynthConfig(width=320, height=180, duration_s=4.0))
    rec = seq.camera.ego_from_cam
    angles = []
    for i in range(len(seq)):
        true = seq.true_ego_from_cam(i)
        cos = np.clip((np.trace(rec[:3, :3].T @ true[:3, :3]) - 1) / 2, -1, 1)
        angles.append(np.degrees(np.arccos(cos)))
    angles = np.array(angles)
    assert angles.max() > 0.05 and angles.max() < 3.0  # never exact, never wild
    assert 1.4 <= rec[2, 3] <= 1.8
    assert np.degrees(seq.camera.horizontal_fov_rad) == pytest.approx(64.5, abs=3.5)


def test_keyframes_at_2_hz_and_poses_rigid():
    seq = SyntheticSequence(1, SynthConfig(width=320, height=180, duration_s=3.0))
    assert len(seq) == 37
    assert [f.index for f in seq.frames if f.keyframe] == list(range(0, 37, 6))
    speeds = np.linalg.norm(np.diff([f.world_from_ego[:2, 3] for f in seq.frames], axis=0), axis=1) * 12
    assert 1.5 < speeds.min() and speeds.max() < 16.0


def test_left_hand_traffic_sequences_exist_and_drive_on_the_left():
    cfg = SynthConfig(width=320, height=180, duration_s=1.0, left_hand_p=1.0, layouts=("corridor",))
    seq = SyntheticSequence(4, cfg)
    assert seq.left_hand
    graph = seq.label(0)
    # Oncoming lanes (running towards the camera) lie to the right in left-hand traffic.
    oncoming = graph.control_points[:, -1, 1] < graph.control_points[:, 0, 1]
    if oncoming.any() and (~oncoming).any():
        assert graph.control_points[oncoming, :, 0].mean() > graph.control_points[~oncoming, :, 0].mean()


def test_gentle_slopes_keep_labels_on_the_road():
    cfg = SynthConfig(slope_share=1.0, duration_s=8.0)
    seq = SyntheticSequence(3, cfg)
    assert 0.015 <= seq.terrain.max_grade <= 0.05
    heights = np.array([f.world_from_ego[2, 3] for f in seq.frames])
    pitches = np.array([np.degrees(np.arcsin(-f.world_from_ego[2, 0])) for f in seq.frames])
    assert np.ptp(heights) > 0.05 and np.abs(pitches).max() > 0.2 and np.abs(pitches).max() < 3.0
    on_road = total = 0
    for pos in range(0, len(seq), 24):
        image, ids, classes = seq.render(pos, with_ids=True)
        world, uv, eye = _projected_labels(seq, pos)
        boxes = seq.renderer._visible_boxes(eye, seq.true_world_from_cam(pos), seq.moving_boxes(pos))
        free = np.array([_first_hit(eye, w, boxes) is None for w in world])
        at_ids, at_cls = ids[uv[:, 1], uv[:, 0]], classes[uv[:, 1], uv[:, 0]]
        total += int(free.sum())
        on_road += int(((at_ids[free] == GROUND_ID) & np.isin(at_cls[free], list(ROAD))).sum())
    print(f"slopes: on road {on_road}/{total}")
    assert total > 200 and on_road / total > 0.95


def test_a_clip_shorter_than_the_body_motion_filter_is_made_and_one_frame_is_refused():
    from lanegraph.errors import InputError

    short = SyntheticSequence(5, SynthConfig(width=160, height=96, duration_s=0.3))  # 5 frames, a 9-tap filter
    assert len(short.frames) == 5 and short.image(4).shape == (96, 160, 3)
    with pytest.raises(InputError, match=r"duration: 0.01 s at 12 Hz is 1 frame; a synthetic clip needs at least 2"):
        SynthConfig(width=160, height=96, duration_s=0.01)  # refused where the clip is described
