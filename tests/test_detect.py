import json

import cv2
import numpy as np
import pytest

from tracker.camera import backproject
from tracker.detect import HandDetector, detect
from tracker.io import RecordingReader
from tracker.model import HandModel, HandShape, Pose
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, SEQUENCES, KinectNoise, sequence_poses

from .conftest import REAL_DATA

SR305 = REAL_DATA / "sr305-open-hand"
ANNOT = json.loads((REAL_DATA / "sr305-open-hand" / "annotations.json").read_text())["frames"]


def near_mask(mask, uv, tol=3):
    u, v = uv
    return mask[max(0, v - tol):v + tol + 1, max(0, u - tol):u + tol + 1].any()


@pytest.mark.parametrize("frame", range(8))
def test_sr305_hand_not_body(frame):
    rec = RecordingReader(SR305)
    d = rec.depth_mm(frame)
    det = detect(d, rec.intrinsics)
    a = ANNOT[str(frame)]
    assert det.found, det.reason
    # the palm circle is inside the hand, around the annotated palm centre
    assert np.hypot(*(det.palm_px - a["palm_center"])) < det.palm_radius_px
    circle = np.zeros(d.shape, np.uint8)
    cv2.circle(circle, tuple(int(x) for x in det.palm_px), int(det.palm_radius_px), 1, -1)
    assert det.mask[circle > 0].mean() > 0.9
    # the hand region holds the whole hand: every fingertip, the palm, the wrist ...
    for f, uv in a["fingertips"].items():
        assert near_mask(det.mask, uv), f"{f} tip {uv} outside the hand region"
    assert near_mask(det.mask, a["wrist"], tol=8)
    # ... and no body pixels: not the body, not the forearm beyond the wrist
    assert not near_mask(det.mask, a["body"], tol=10)
    if a["arm"] is not None:
        assert not det.mask[a["arm"][1], a["arm"][0]]
    z = d[det.mask]
    assert z.max() - z.min() < 200                 # hand depth only, no torso behind it
    assert np.linalg.norm(det.points - det.palm_surface, axis=1).max() < 0.2


def test_no_hand_cases(K):
    H, W = K.height, K.width
    rng = np.random.default_rng(3)
    frames = {
        "all zeros": np.zeros((H, W), np.float32),
        "a far wall only": np.full((H, W), 2500.0, np.float32),
        "a wall in range": np.full((H, W), 1100.0, np.float32) + rng.normal(0, 2, (H, W)),
        "uniform noise": rng.uniform(300, 1500, (H, W)).astype(np.float32),
        "specks on a far wall": np.where(rng.random((H, W)) < 0.01, rng.uniform(300, 900, (H, W)),
                                         2500.0).astype(np.float32),
        "one near pixel": np.where(np.arange(H * W).reshape(H, W) == 5000, 400.0, 0.0).astype(np.float32),
        "NaNs": np.full((H, W), np.nan, np.float32),
    }
    for name, d in frames.items():
        det = detect(d, K)
        assert not det.found, name
        assert det.reason, name
    with Renderer(K, HandModel(HandShape(scale=0.35))) as r:       # a hand far too small
        det = detect(r.render(Pose(palm_center=[0, 0, -0.6])).depth_mm, K)
        assert not det.found and "small" in det.reason
    with Renderer(K) as r:                                          # a hand out of range
        assert not detect(r.render(Pose(palm_center=[0, 0, -2.2])).depth_mm, K).found
    with pytest.raises(ValueError, match="640 x 480"):
        detect(np.zeros((480, 640), np.float32), K)


def _coverage(det, labels, depth):
    hand = (labels >= 1) & (labels <= 6) & (depth > 0)
    return (det.mask & hand).sum() / hand.sum()


@pytest.mark.parametrize("hand", ["right", "left"])
def test_tracks_every_sequence(K, hand):
    """Over every sequence with sensor noise the hand is found and covered."""
    rng = np.random.default_rng(0)
    with Renderer(K, HandModel(HandShape(hand=hand)), background_mm=BACKGROUND_MM) as r:
        for name in SEQUENCES:
            det = HandDetector(K)
            cover, err = [], []
            for p in sequence_poses(name)[::4]:
                rr = r.render(p, with_points=False)
                d = KinectNoise().apply(rr.depth_mm, rng)
                found = det.detect(d)
                assert found.found, (name, found.reason)
                cover.append(_coverage(found, rr.labels, d))
                err.append(np.linalg.norm(found.palm_center - p.palm_center))
            assert np.median(cover) > 0.9 and np.min(cover) > 0.6, (name, np.median(cover), np.min(cover))
            assert np.median(err) < 0.015, (name, np.median(err))


def test_recovers_when_the_hand_jumps(K):
    """A wrong Kalman prediction (hand re-enters elsewhere, moves fast) does not lose it."""
    det = HandDetector(K)
    with Renderer(K, background_mm=BACKGROUND_MM) as r:
        for x in (-0.08, -0.08, -0.079):
            det.detect(r.render(Pose(palm_center=[x, 0.0, -0.55])).depth_mm)
        empty = np.full((K.height, K.width), BACKGROUND_MM, np.float32)
        assert not det.detect(empty).found
        for x in (-0.08, 0.09):                      # back, then a jump across the image
            det.detect(r.render(Pose(palm_center=[-0.08, 0.0, -0.55])).depth_mm)
            found = det.detect(r.render(Pose(palm_center=[x, 0.0, -0.55])).depth_mm)
            assert found.found
            assert np.linalg.norm(found.palm_center[:2] - [x, 0.0]) < 0.02


def test_palm_center_is_behind_the_skin(K):
    with Renderer(K) as r:
        p = Pose(palm_center=[0.01, -0.02, -0.5])
        det = detect(r.render(p).depth_mm, K)
    assert det.found
    assert det.palm_center[2] < det.palm_surface[2]
    assert np.linalg.norm(det.palm_center - p.palm_center) < 0.012
    u, v = det.palm_px
    assert np.allclose(det.palm_surface, backproject(u, v, -det.palm_surface[2], K))


@pytest.mark.parametrize("z", [-0.8, -0.9])
def test_far_upright_arm_the_palm_not_the_forearms_end(z):
    """Far from a ToF camera the whole upright forearm is in view, its end as near as the hand:
    the palm is searched around each cluster of the nearest readings, not their mean (which
    fell on the forearm, 0.38 m below the palm, and the tracker followed the forearm's end)."""
    from tracker.noise import noise_model

    sensor = noise_model("tof")
    K = sensor.camera
    p = Pose(palm_center=[-0.013, -0.006, z])
    with Renderer(K, background_mm=BACKGROUND_MM) as r:
        d = sensor.apply(r.render(p, with_points=False).depth_mm, np.random.default_rng(1))
    bottom = np.flatnonzero((d > 0) & (d < 1500))[-1] // d.shape[1]
    assert bottom < d.shape[0] - 5, "the forearm's end must lie in the frame"
    det = detect(d, K)
    assert det.found, det.reason
    assert np.linalg.norm(det.palm_center - p.palm_center) < 0.02


def test_a_wall_a_hands_width_behind_stays_out_of_the_hand():
    """A wall 9 cm behind the palm is within the palm band of the hand's nearest reading, and
    its readings around the band's edge fell into specks, each joined to the hand as a 'part'
    split off by depth steps; the palm circle then lay on the wall (gestures cell, frames 103
    to 106 restarted and the cell's error was 7.2 deg with Kinect noise). Parts are now judged
    whole: the wall is one part, larger than a hand, and stays out. (Where the tilted
    forearm's far end reaches the wall, as on the first frame here, hand and wall are one
    object without a step between them, and the wall within a hand's reach of the palm stays
    in the object: not solved yet.)"""
    from tracker.bench_motions import CELLS as MOTION_CELLS
    from tracker.noise import noise_model

    sensor = noise_model("kinect")      # (a ToF frame's mixed readings join hand and wall
    K = sensor.camera                   # until the tracker's clean-up drops them)
    poses = MOTION_CELLS[0].poses(150)[60:150:6]
    rng = np.random.default_rng(1)
    det = HandDetector(K)
    with Renderer(K, background_mm=640.0) as r:
        for p in poses:
            d = sensor.apply(r.render(p, with_points=False).depth_mm, rng)
            found = det.detect(d)
            assert found.found, found.reason
            assert np.linalg.norm(found.palm_center - p.palm_center) < 0.02
            wall = found.object_mask & (d > 625.0)
            if p is not poses[0]:
                assert wall.sum() < 0.05 * found.object_mask.sum(), (wall.sum(), found.object_mask.sum())
