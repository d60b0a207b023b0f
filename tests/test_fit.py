"""The label-free fit measure (tracker.fit) and the distances to the skin it rests on."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from tracker.camera import Intrinsics
from tracker.fit import Fit, FitMeasure, SkinDistance, region_points, segment_hand
from tracker.model import ANGLE_INDEX, HandModel, HandShape, Pose
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, sequence_poses

K = Intrinsics.kinect_qvga()


@pytest.mark.parametrize("hand,scale,width", [("right", 1.0, 1.0), ("left", 0.87, 1.0), ("right", 1.05, 1.15),
                                              ("left", 0.9, 0.88)])
def test_skin_distance_matches_a_dense_sample(hand, scale, width):
    # the capsule and distance-grid distances agree with brute force on 300 000 samples of the
    # posed mesh, for points up to a few cm outside it, wrist bent, hand scaled, the palm wider
    # or narrower (its scale-1 grid then scaled across)
    m = HandModel(HandShape(hand=hand, scale=scale, palm_width=width))
    sd = SkinDistance(m)
    rng = np.random.default_rng(0)
    angles = np.radians(rng.uniform(-10, 40, len(ANGLE_INDEX)))
    angles[ANGLE_INDEX["wrist_flex"]], angles[ANGLE_INDEX["wrist_dev"]] = 0.4, -0.2
    pose = Pose([0.0, 0.0, -0.5], rng.uniform(-0.5, 0.5, 3), angles)
    mesh = m.mesh(pose)
    dense, _ = trimesh.sample.sample_surface(mesh, 300000, seed=1)
    vi = rng.integers(0, len(mesh.vertices), 2000)
    q = mesh.vertices[vi] + mesh.vertex_normals[vi] * np.abs(rng.normal(0, 0.01, (2000, 1)))
    ref = cKDTree(np.vstack([dense, mesh.vertices])).query(q)[0]
    err = np.abs(sd.distance(q, pose) - ref)
    assert np.median(err) < 1e-4 and np.quantile(err, 0.95) < 5e-4      # 0.1 and 0.5 mm


def test_segment_hand_takes_the_nearest_object_and_cuts_it():
    d = np.zeros((K.height, K.width), np.float32)
    d[100:140, 100:200] = 600.0                  # a hand-sized object at 0.6 m
    d[10, 300] = 300.0                           # a lone reading nearer: no 5 x 5 block, ignored
    d[150:230, 120:200] = 720.0                  # a bigger object 12 cm behind: in the band,
    h = segment_hand(d, K)                       # but its nearest reading is > 100 mm behind
    assert h.mask[120, 150] and not h.mask[200, 160] and h.mask.sum() == 40 * 100
    d[150:230, 120:200] = 690.0                  # 9 cm behind: it competes, and is larger
    assert segment_hand(d, K).mask[200, 160]
    d[60:65, 20:25] = 400.0                      # a 5 x 5 patch nearer than all: survives the
    h = segment_hand(d, K)                       # opening, and the band 400 + 150 holds only it
    assert h.mask.sum() == 25 and h.mask[62, 22]
    # the cut: of a long object, only what lies within 250 mm of its nearest point
    d = np.zeros((K.height, K.width), np.float32)
    d[100:110, :] = np.linspace(600.0, 700.0, K.width)[None]
    h = segment_hand(d, K)
    assert 0 < h.mask.sum() < 10 * K.width
    assert np.linalg.norm(h.points - h.points[np.argmax(h.points[:, 2])], axis=1).max() <= 0.25


@pytest.fixture(scope="module")
def frame():
    m = HandModel()
    pose = sequence_poses("grasp")[30]
    with Renderer(K, m, background_mm=BACKGROUND_MM) as r:
        depth = KinectNoise().apply(r.render(pose, with_points=False).depth_mm,
                                    np.random.default_rng(0))
    return m, pose, depth


def test_the_true_pose_fits_and_a_wrong_one_does_not(frame):
    m, pose, depth = frame
    fm = FitMeasure(m)
    hand = segment_hand(depth, K)
    fit = fm.measure(pose, hand, K)
    assert fit.ok and fit.data_to_model_mm < 2.0 and fit.model_to_data < 0.03
    shifted = pose.copy()
    shifted.palm_center = pose.palm_center + [0.02, 0.0, 0.0]     # 2 cm to the side
    bad = fm.measure(shifted, hand, K)
    assert not bad.ok and bad.model_to_data > 0.15
    behind = pose.copy()
    behind.palm_center = pose.palm_center + [0.0, 0.0, -0.06]     # 6 cm behind the hand
    assert not fm.measure(behind, hand, K).ok
    assert Fit.none().to_json() == {"data_to_model_mm": float("inf"), "model_to_data": 1.0, "ok": False,
                                    "unexplained": 1.0}
    assert not fm.measure(None, hand, K).ok


def test_region_points_keeps_the_ball(frame):
    m, pose, depth = frame
    h = region_points(depth, depth > 0, K, pose.palm_center, 0.1)
    assert len(h.points) > 500
    assert np.linalg.norm(h.points - pose.palm_center, axis=1).max() <= 0.1
    assert h.mask.sum() == len(h.points) and (h.depth_mm[h.mask] > 0).all()


def test_a_fist_over_an_open_hand_fits_but_leaves_its_fingers_unexplained():
    """The measure's two terms pass a fist laid over an open hand's palm: its points lie on the
    palm and the forearm, and the palm's skin on the hand (on a real SR305 frame held still the
    model collapsed so: data to model 6 mm, model to data 1 %, every tip 100 px off). The share
    of the hand's points more than 15 mm from the skin tells it (the tracker's test, Fit.holds):
    measured 0.18 here, 0 for the true pose."""
    from tracker.config import TrackerConfig
    from tracker.model import ANGLE_NAMES, FINGERS

    m = HandModel()
    pose = sequence_poses("abduction")[0]
    with Renderer(K, m, background_mm=BACKGROUND_MM) as r:
        depth = KinectNoise().apply(r.render(pose, with_points=False).depth_mm, np.random.default_rng(0))
    hand = region_points(depth, (depth > 0) & (depth < 1500), K, pose.palm_center, TrackerConfig().hand_reach_m)
    fm = FitMeasure(m)
    true = fm.measure(pose, hand, K)
    assert true.holds() and true.unexplained < 0.01
    fist = pose.copy()
    fist.angles = np.array([np.radians(100 if n.endswith("flex") and n.split("_")[0] in FINGERS[1:] else
                                       60 if n.startswith("thumb") and n.endswith("flex") else 0)
                            if n.split("_")[0] in FINGERS else a for n, a in zip(ANGLE_NAMES, pose.angles)])
    fit = fm.measure(fist, hand, K)
    assert fit.ok and fit.unexplained > 0.16 and not fit.holds(), fit
    assert fit.to_json()["unexplained"] == pytest.approx(fit.unexplained, abs=1e-4)
