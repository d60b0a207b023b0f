"""Pose estimation (section 8) and the whole tracker: building blocks, accuracy, robustness."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tracker.camera import Intrinsics, project
from tracker.evaluate import evaluate, read_track
from tracker.io import RecordingReader
from tracker.model import (ANGLE_NAMES, FINGER_ANGLE_INDEX, FINGERS, HandModel, HandShape, Pose, euler_to_matrix,
                           matrix_to_euler, rotation_angle)
from tracker.pipeline import Tracker
from tracker.chains import FingerChains
from tracker.palm import palm_normal, palm_plane_inliers, rotation_from_vectors
from tracker.pose import PoseEstimator
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, render_sequence, sequence_poses

K = Intrinsics.kinect_qvga()
EQ1 = np.array([[-15.0, 15.0], [-15.0, 15.0], [-90.0, 90.0]])


@pytest.mark.parametrize("hand", ["right", "left"])
def test_finger_chains_match_the_model(hand):
    m = HandModel(HandShape(hand=hand))
    ch = FingerChains(m)
    rng = np.random.default_rng(0)
    free = ch.lo + (ch.hi - ch.lo) * rng.random((5, 3))
    _, joints = m.local_transforms(ch.angles_of(free, np.zeros(len(ANGLE_NAMES))))
    ref = np.array([[joints[1 + 4 * i + k] for k in range(4)] for i in range(5)])
    assert np.abs(ch.joints(free[:, None])[:, 0] - ref).max() < 1e-12


def test_rotation_from_palm_vectors_round_trip():
    # eq. (8) takes rz from the image direction; with rx, ry inside eq. (1) the approximation
    # costs at most a few degrees
    for r in [(10, -12, 40), (-14, 5, -80), (0, 0, 0), (5, 14, 10)]:
        R = euler_to_matrix(*np.radians(r))
        got = np.degrees(rotation_from_vectors(R[:, 2], np.array([R[0, 1], -R[1, 1]]), EQ1))
        assert np.abs(got - r).max() < 3.0, (r, got)


def test_palm_normal_faces_the_camera():
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-0.04, 0.04, (300, 2)), rng.normal(0, 0.001, 300)] + [0, 0, -0.5]
    n = palm_normal(pts)
    assert n[2] > 0.99


def test_palm_plane_ignores_fingers_in_front():
    # a palm tilted by 10 degrees with curled fingers lying 15-25 mm in front of its upper half,
    # a third of the points: plain PCA tilts toward them, the RANSAC plane does not
    rng = np.random.default_rng(2)
    R = euler_to_matrix(*np.radians([10.0, 0.0, 0.0]))
    palm = np.c_[rng.uniform(-0.04, 0.04, (600, 2)), rng.normal(0, 0.0015, 600)]
    fingers = np.c_[rng.uniform(-0.04, 0.04, 300), rng.uniform(0.0, 0.05, 300), rng.uniform(0.015, 0.025, 300)]
    pts = np.vstack([palm, fingers]) @ R.T + [0, 0, -0.5]
    truth = R[:, 2]
    keep = palm_plane_inliers(pts, 0.004)
    assert keep[:600].mean() > 0.9 and keep[600:].mean() < 0.05
    assert np.degrees(np.arccos(palm_normal(pts[keep]) @ truth)) < 1.0
    assert np.degrees(np.arccos(palm_normal(pts) @ truth)) > 5.0


@pytest.mark.parametrize("hand", ["right", "left"])
def test_palm_icp_recovers_tilt_and_centre(hand):
    # the palm ICP is off by default (the whole-pose refinement follows it); it is tested on
    # with the iterations it had when it was the tracker's palm fit
    from tracker.config import PoseConfig

    m = HandModel(HandShape(hand=hand))
    est = PoseEstimator(K, m, PoseConfig(palm_icp_iterations=3))
    truth = Pose([0.01, -0.01, -0.5], np.radians([8.0, -6.0, 30.0]), np.zeros(len(ANGLE_NAMES)))
    with Renderer(K, m, background_mm=BACKGROUND_MM) as scene:
        r = scene.render(truth)
    v, u = r.pixels.T
    palm = r.points[r.labels[v, u] == 1]
    start = Pose(truth.palm_center + [0.005, -0.01, 0.02], truth.rotation + np.radians([4.0, -4.0, 0.0]),
                 truth.angles)
    got = est.refine_palm(start, palm)
    assert np.degrees(np.abs(got.rotation - truth.rotation)).max() < 1.0
    assert np.linalg.norm(got.palm_center - truth.palm_center) < 0.003


def test_ik_reaches_the_fingertips():
    m = HandModel()
    est = PoseEstimator(K, m)
    ch = est.chains
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(10):
        free = ch.lo + (ch.hi - ch.lo) * rng.random((5, 3))
        pose = Pose([0.02, 0.01, -0.5], np.radians([8, -5, 30]), ch.angles_of(free, np.zeros(len(ANGLE_NAMES))))
        tips = m.forward(pose).fingertips
        start = ch.angles_of(np.clip(free + np.radians(rng.normal(0, 8, (5, 3))), ch.lo, ch.hi), np.zeros(len(ANGLE_NAMES)))
        angles, fitted = est.solve_fingers(Pose(pose.palm_center, pose.rotation, start),
                                           {f: tips[i] for i, f in enumerate(FINGERS)})
        assert set(fitted.values()) == {"tip"}
        errs.append(np.linalg.norm(m.forward(Pose(pose.palm_center, pose.rotation, angles)).fingertips - tips, axis=1))
    assert np.median(errs) < 0.002 and np.percentile(errs, 90) < 0.005


def _track(poses, hand="right", blank=(), **tracker_kw):
    m = HandModel(HandShape(hand=hand))
    rng = np.random.default_rng(1)
    out = []
    with Renderer(K, m, background_mm=BACKGROUND_MM) as scene, Tracker(K, hand=hand, **tracker_kw) as tr:
        for i, p in enumerate(poses):
            depth = np.zeros((K.height, K.width), np.float32) if i in blank else \
                KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng)
            s = tr.update(depth)
            err = np.degrees(np.abs(s.pose.angles - p.angles)).mean() if s.hand_found else None
            tip = np.linalg.norm(np.array([s.model_fingertips[f] for f in FINGERS]) -
                                 m.forward(p).fingertips, axis=1).mean() if s.hand_found else None
            out.append((s, err, tip))
    return out


def test_tracks_the_rotation_sequence():
    # measured on these 90 noisy frames: mean local error 0.60 deg (all angles, wrist too),
    # worst global axis 1.35 deg; the bench's 300 frames: 0.63 deg, 100 % within 3 deg
    poses = sequence_poses("rotation")[:90]
    res = _track(poses)
    assert all(s.hand_found for s, _, _ in res)
    assert np.mean([e for _, e, _ in res]) < 1.0
    g = np.array([np.degrees(np.abs(s.pose.rotation - p.rotation)) for (s, _, _), p in zip(res, poses)])
    assert np.all(g.max(1) < 3.0)
    line = res[-1][0].to_json()
    assert line["fit"]["ok"] and line["fit"]["data_to_model_mm"] < 2.0
    assert line["hand_shape"]["scale"] == pytest.approx(1.0, abs=0.03)


@pytest.mark.slow
def test_the_papers_modes_track_end_to_end():
    """The paper's own method (parse_mode and pose_mode "paper"), with and without the
    refinement of beyond the paper, on 60 noisy single-finger frames. Measured: mean local error
    10.6 deg without the refinement (worst global axis 6.8 deg) and 5.9 deg with it (2.9 deg);
    the default tracker: 0.8 deg. Bounds a quarter above."""
    import dataclasses

    from tracker.config import TrackerConfig
    from tracker.model import FINGER_ANGLE_INDEX

    poses = sequence_poses("single-finger")[:60]
    got = {}
    for refine in (False, True):
        cfg = dataclasses.replace(TrackerConfig(), refine_pose=refine)
        res = _track(poses, parse_mode="paper", pose_mode="paper", config=cfg)
        assert all(s.hand_found for s, _, _ in res)
        got[refine] = (np.mean([np.degrees(np.abs(s.pose.angles - p.angles)[FINGER_ANGLE_INDEX]).mean()
                                for (s, _, _), p in zip(res, poses)]),
                       max(np.degrees(np.abs(s.pose.rotation - p.rotation)).max() for (s, _, _), p in zip(res, poses)))
    assert got[False][0] < 13.0 and got[False][1] < 8.5, got
    assert got[True][0] < 7.5 and got[True][1] < 3.6, got


def test_left_hand_sequence():
    # measured: mean local error 0.62 deg, median model tip error 1.4 mm
    res = _track(sequence_poses("abduction")[:60], hand="left")
    assert all(s.hand_found for s, _, _ in res)
    assert np.mean([e for _, e, _ in res]) < 1.2
    assert np.median([t for _, _, t in res]) < 0.003


def test_tracked_fist_reports_no_finger_tip():
    """Tracking into a fist with noise: on the fist's frames the tracker reports no fingertip
    but the thumb's (the curled fingers' knuckles are extrema; the finger-end test and the
    pose stage drop them), and its fingers are fitted curled."""
    from tracker.synth import FIST

    poses = sequence_poses("grasp")
    fist = [i for i, p in enumerate(poses) if np.allclose(p.angles, FIST, atol=np.radians(2))]
    first = [i for i in fist if i < fist[0] + 24]          # the first fist, held
    res = _track(poses[:first[-1] + 1])
    for i in first:
        s = res[i][0]
        shown = {f for f in FINGERS if s.fingertips[f] is not None}
        assert shown <= {"thumb"}, f"frame {i}: {sorted(shown)}"
    assert np.mean([res[i][1] for i in first]) < 2.5          # measured 1.26 deg


def test_restarts_when_the_hand_comes_back():
    # the hand leaves the view for 20 frames: nothing is reported meanwhile, and on its
    # return the tracker starts again and fits it (measured: model tips 5.8 mm, local 3.1 deg
    # on the first frame back, then 2.0-2.5 mm and under 1.6 deg)
    poses = sequence_poses("single-finger")[:70]
    blank = set(range(25, 45))
    res = _track(poses, blank=blank)
    assert not any(res[i][0].hand_found for i in blank)
    back = res[45:50]
    assert back[0][0].hand_found and back[0][0].initialized
    assert back[0][2] < 0.012 and max(t for _, _, t in back[1:]) < 0.005
    assert max(e for _, e, _ in back[1:]) < 3.0


def _turn_and_back(turn_deg, seconds=0.7, fps=30.0):
    """Two seconds of the open hand, turned by ``turn_deg`` (rx, ry, rz) and back in ``seconds``
    (minimum jerk: the peak speed is 1.9 times the mean, 160 deg/s for 30 deg in 0.7 s)."""
    p0 = sequence_poses("single-finger")[0]
    s = np.clip((np.arange(int(2 * fps)) / fps - 0.6) / (seconds / 2), 0.0, 2.0)
    x = np.where(s < 1, s, 2 - s)
    out = []
    for e in 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5:
        p = p0.copy()
        p.rotation = p0.rotation + np.radians(np.asarray(turn_deg, float)) * e
        out.append(p)
    return out


@pytest.mark.parametrize("scale,turn,bound", [(1.15, (0, 0, 30), 40.0), (0.85, (20, 0, 0), 18.0)])
def test_a_fast_turn_of_the_hand_does_not_fold_its_fingers(scale, turn, bound):
    """A whole-hand turn at up to 160 deg/s leaves the paper stages' rotation behind; the
    refinement then explained the turned hand by folding fingers, for a third of a second. The
    motion's predicted rotation is refined beside the stages' when they disagree, and the
    better fit kept. Measured, worst finger angle error over the turn: scale 1.15 rz 21.7 deg
    (110 without the check), 5.1 with the prediction's refinement; scale 0.85 rx 9.8 deg (25.4
    without), and with the prediction's refinement 26.8 on one frame (frame 40: the per-finger
    search folds the pinky, the next frame 2.7) and under 10 on every other. No finger may stay
    folded: at most one frame over the bound."""
    poses = _turn_and_back(turn)
    rng = np.random.default_rng(1)
    errs = []
    with Renderer(K, HandModel(HandShape(scale=scale)), background_mm=BACKGROUND_MM) as scene, \
            Tracker(K) as tr:
        for p in poses:
            s = tr.update(KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng))
            errs.append(np.degrees(np.abs(s.pose.angles - p.angles))[FINGER_ANGLE_INDEX].max())
    errs = np.array(errs)
    assert (errs[20:] > bound).sum() <= 1 and errs[20:].max() < 45.0, np.round(errs, 1)


def test_a_tilted_palm_is_tracked_without_restarts():
    """The forearm's image direction is not rz: a palm tilted by up to 40 deg turns it by 50 to
    65 deg from rz, and comparing the two took 17 of the first 21 frames of this cell for cuts
    in the video (each a start, 60 to 200 ms). The test now compares it with the direction of
    the last pose's model forearm, projected: measured on these 40 frames, 1 start, and the
    detected forearm's turn from the true pose's 5.4 deg (median; 1.1 over 150 frames), 17 deg
    at most, where the old comparison's median was 31 deg."""
    from tracker.bench_variation import Cell

    cell = Cell("abduction", "tilt")
    poses = cell.poses(40)
    rng = np.random.default_rng(1)
    starts, turns, naive = 0, [], []
    with Renderer(K, HandModel(cell.shape), background_mm=BACKGROUND_MM) as scene, Tracker(K) as tr:
        for i, p in enumerate(poses):
            s = tr.update(KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng), t=i / 30)
            starts += s.initialized
            turn = tr.estimator.forearm_turn(s.detection, p)
            if turn is not None:
                turns.append(abs(np.degrees(turn)))
                naive.append(abs(np.degrees(np.angle(np.exp(1j * (tr._forearm_rz(s.detection) - p.rotation[2]))))))
    assert starts <= 2, starts
    assert len(turns) > 30 and np.median(turns) < 10.0 and max(turns) < 25.0, np.round(turns, 1)
    assert np.median(naive) > 25.0, np.round(naive, 1)      # what the old test compared


def test_the_global_error_counts_one_rotation_named_two_ways():
    """Beyond ry = +-90 deg the tracker names a rotation (rx + 180, 180 - ry, rz + 180) where
    its truth says (rx, ry, rz): the same rotation, 0 deg off, not 180 on two axes."""
    from tracker.evaluate import frame_errors

    truth = {"hand_found": True, "angles_deg": {}, "global_rotation_deg": [2.0, 149.0, -3.0],
             "palm_center": [0.0, 0.0, -0.5], "fingertips": {}, "model_fingertips": {}}
    named = np.degrees(matrix_to_euler(euler_to_matrix(*np.radians([2.0, 149.0, -3.0]))))
    assert abs(named[1]) < 90.0                       # the tracker's own naming
    line = dict(truth, global_rotation_deg=list(named + [0.5, -0.5, 1.0]))
    assert np.allclose(frame_errors(line, truth)["global_deg"], [0.5, 0.5, 1.0], atol=1e-6)
    line = dict(truth, global_rotation_deg=[2.0, 140.0, -3.0])    # a real 9 deg off
    assert np.allclose(frame_errors(line, truth)["global_deg"], [0.0, 9.0, 0.0], atol=1e-6)


def test_a_palm_turned_through_edge_on_stays_tracked():
    """An open hand turning its palm from the camera to edge-on and on to 115 deg (the back of
    the hand half toward the camera). Edge-on, the palm's inscribed circle is its thickness,
    13 to 18 mm, under the detector's bound of 18 mm: the hand was lost at ry 90 to 103 deg and
    started again, taken for the back of a hand, 172 to 178 deg off on every later frame. While
    tracking, the bound is 9 mm (DetectConfig.tracked_palm_radius_min_m): measured, every frame
    found, the rotation within 1.0 deg."""
    from tracker.synth import _min_jerk

    n = 45
    ry = np.radians(115) * _min_jerk(np.arange(n) / (n - 1))
    rng = np.random.default_rng(1)
    found, errs = 0, []
    with Renderer(K, HandModel(), background_mm=BACKGROUND_MM) as scene, Tracker(K) as tr:
        for i, a in enumerate(ry):
            p = Pose([0.0, 0.0, -0.55], [0.0, a, 0.0])
            s = tr.update(KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng), t=i / 30)
            found += s.hand_found
            if s.hand_found:
                errs.append(np.degrees(rotation_angle(euler_to_matrix(*s.pose.rotation) @
                                                      euler_to_matrix(*p.rotation).T)))
    assert found == n, found
    assert max(errs) < 4.0, np.round(errs, 1)


@pytest.mark.parametrize("scale,hand", [(0.88, "right"), (1.12, "left")])
def test_a_first_start_tries_the_scale_the_open_hand_suggests(scale, hand):
    """Before the shape is estimated, a start on a hand 12 % off the model's size bent the
    model's fingers to reach its tips (or left them short) and the shape's estimate took a
    second to undo it. The start now also tries the scales the palm circle and the fingers'
    reach suggest, and the fit chooses. Measured on abduction's first frame: scale 0.86 and
    1.11, mean finger angle error 1.8 and 1.1 deg (at scale 1: 7.3 and 1.8 deg)."""
    p = sequence_poses("abduction")[0]
    with Renderer(K, HandModel(HandShape(scale=scale, hand=hand)), background_mm=BACKGROUND_MM) as scene:
        depth = KinectNoise().apply(scene.render(p, with_points=False).depth_mm, np.random.default_rng(1))
    with Tracker(K, hand=hand) as tr:
        s = tr.update(depth)
    err = np.degrees(np.abs(s.pose.angles - p.angles))[FINGER_ANGLE_INDEX]
    assert s.initialized and s.shape.scale == pytest.approx(scale, rel=0.03)
    assert err.mean() < 3.0, np.round(err, 1)


def test_the_shape_learns_from_folded_fingers_once_near():
    """The shape summed only frames with 3 straight fingers; a grasp shows them for its first
    24 frames, and a finger too long is bent a little to fit an open frame, so its length
    hardly shows there: the grasp with finger draw #2 settled 1.4 % off (median over the
    fingers, 2.4 % the worst), and its fist phase took 2.4 deg of local error against 1.3 for
    the nominal hand. Once the estimate has come near the answer, frames with folded fingers
    are summed too (ShapeConfig.folded_once_near). Measured over these 100 frames, from frame
    70 on: 0.39 % and 0.87 %, 42 folded frames summed (without: 1.39 % and 2.41 %, none)."""
    from tracker.bench_variation import Cell, shape_errors

    cell = Cell("grasp", "fingers", seed=2)
    poses = cell.poses(100)
    rng = np.random.default_rng(1)
    folded, shapes = 0, []
    with Renderer(K, HandModel(cell.shape), background_mm=BACKGROUND_MM) as scene, Tracker(K) as tr:
        pip = [ANGLE_NAMES.index(f"{f}_pip_flex") for f in ("index", "middle", "ring", "pinky")]
        for p in poses:
            est = tr.shape_estimator
            before = (est.frames, est.steps)
            s = tr.update(KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng))
            folded += np.degrees(p.angles[pip]).mean() > 60 and (est.frames, est.steps) != before
            shapes.append(s.shape)
    err = shape_errors(shapes, cell.shape, after=70)
    assert folded > 20
    assert err["finger_error_pct"] < 0.8 and err["worst_finger_error_pct"] < 1.5, err


def test_wrong_frame_size_is_a_clear_error():
    with Tracker(K) as tr, pytest.raises(ValueError, match="320 x 240"):
        tr.update(np.zeros((100, 100)))


@pytest.mark.slow
def test_track_cli_skips_corrupt_frames(tmp_path):
    rec = tmp_path / "rec"
    render_sequence(sequence_poses("abduction")[:24], rec, noise="kinect")
    for i in (10, 11):
        p = rec / "depth" / f"{i:06d}.png"
        p.write_bytes(p.read_bytes()[:200])          # truncated PNGs in the middle
    out = tmp_path / "t.jsonl"
    r = subprocess.run([sys.executable, "-m", "tracker", "track", str(rec), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    warnings = [l for l in r.stderr.splitlines() if l.startswith("warning:")]
    assert len(warnings) == 2 and "000010.png" in warnings[0] and "000011.png" in warnings[1]
    track = read_track(out)
    assert [t["frame"] for t in track] == list(range(24))
    assert [t["frame"] for t in track if "skipped" in t] == [10, 11]
    assert sum(t["hand_found"] for t in track) == 22
    # the rest is tracked: the metrics of eval over the readable frames
    from tracker.io import RecordingReader

    res, per = evaluate(track, RecordingReader(rec).ground_truth())
    assert res["local_pose_error_deg"] < 6.0
    assert res["fingertips_found_pct"] > 80.0
    r = subprocess.run([sys.executable, "-m", "tracker", "eval", str(rec), "--track", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "local pose error" in r.stdout and "tracked on 91.7 %" in r.stdout
    line = json.loads(out.read_text().splitlines()[0])
    assert set(line) >= {"frame", "t", "hand_found", "palm_center", "global_rotation_deg", "angles_deg",
                         "fingertips", "fingertips_px", "model_fingertips", "timing_ms"}
    # never overwritten without asking
    r = subprocess.run([sys.executable, "-m", "tracker", "track", str(rec), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "refusing to overwrite" in r.stderr and len(r.stderr.splitlines()) == 1


@pytest.mark.slow
def test_track_cli_on_the_sr305_frames(tmp_path):
    from tests.conftest import REAL_DATA

    sr305 = REAL_DATA / "sr305-open-hand"
    # 640 x 480 real frames: tracked at 320 x 240, pixels given back at 640 x 480
    out = tmp_path / "t.jsonl"
    r = subprocess.run([sys.executable, "-m", "tracker", "track", str(sr305), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    track = read_track(out)
    assert len(track) == 8 and all(t["hand_found"] for t in track)
    # every frame: five tips, one on each finger, each within 15 px of the hand-annotated
    # tip (assets/real/sr305-open-hand/annotations.json, made by eye); the fitted model's tips too
    truth = json.loads((REAL_DATA / "sr305-open-hand" / "annotations.json").read_text())
    for t in track:
        true = truth["frames"][str(t["frame"])]["fingertips"]
        for f in FINGERS:
            uv, model_uv = t["fingertips_px"][f], t["model_fingertips"][f]
            assert uv is not None, f"frame {t['frame']}: no {f} tip"
            err = np.hypot(*(np.asarray(uv) - true[f]))
            assert err < 15, f"frame {t['frame']}: {f} tip {err:.0f} px from the annotation"
            m = project(np.asarray(model_uv)[None], RecordingReader(sr305).intrinsics)[0]
            err = np.hypot(*(m - true[f]))
            assert err < 15, f"frame {t['frame']}: model's {f} tip {err:.0f} px off"
        assert set(t["fit"]) == {"data_to_model_mm", "model_to_data", "ok", "unexplained"}
    # eval without gt.jsonl: the label-free fit and the annotated tips
    r = subprocess.run([sys.executable, "-m", "tracker", "eval", str(sr305), "--track", str(out),
                        "--plots", str(tmp_path / "plots")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "the model explains the depth on" in r.stdout and "40 of 40 on the model" in r.stdout
    assert (tmp_path / "plots" / "fit_frames.png").is_file()


@pytest.mark.slow
def test_sr305_gestures_tips_and_calibration(tmp_path):
    """The counting gestures (folded fingers, the thumb tucked): the annotated tips found on
    the fitted model (measured 39 of 55 within 15 px; the goal is all of them), and a shape
    written by calibrate that track --shape then keeps."""
    from tests.conftest import REAL_DATA
    from tracker.evaluate import read_annotations, tips_against_annotations

    rec = REAL_DATA / "sr305-gestures"
    shape = tmp_path / "shape.json"
    r = subprocess.run([sys.executable, "-m", "tracker", "calibrate", str(rec), "--out", str(shape)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    scale = json.loads(shape.read_text())["hand_shape"]["scale"]
    assert 0.85 < scale < 1.1
    out = tmp_path / "t.jsonl"
    r = subprocess.run([sys.executable, "-m", "tracker", "track", str(rec), "--out", str(out),
                        "--shape", str(shape)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    track = read_track(out)
    assert all(t["hand_shape"]["scale"] == pytest.approx(scale) for t in track)
    t = tips_against_annotations(track, read_annotations(rec), RecordingReader(rec).intrinsics)
    assert t["annotated"] == 55 and t["model"] >= 34, t
    bad = subprocess.run([sys.executable, "-m", "tracker", "track", str(rec), "--out", str(out),
                          "--overwrite", "--shape", str(tmp_path / "none.json")],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and "none.json: cannot read" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("name,least", [("sr305-open-hand", 8), ("sr305-gestures", 10)])
def test_a_fresh_tracker_starts_on_the_hand_not_the_body(name, least):
    """Each real frame given alone to a fresh tracker (a user who starts the app with the hand
    up): in six gesture frames the person's belly is nearer than the hand and the detector
    alone takes it; the start tries the frame's other plausible objects and keeps the one the
    model explains best (measured: 8 of 8 and 10 of 11 frames on the hand, was 8 and 5)."""
    from tests.conftest import REAL_DATA

    rec = RecordingReader(REAL_DATA / name)
    ann = json.loads((REAL_DATA / name / "annotations.json").read_text())["frames"]
    on_hand = 0
    for i in range(len(rec)):
        with Tracker(rec.intrinsics) as tr:
            s = tr.update(rec.depth_mm(i))
        palm = np.array(ann[str(i)]["palm_center"])
        on_hand += s.hand_found and np.hypot(*(s.detection.palm_px * 2 - palm)) < 30
    assert on_hand >= least


def test_the_motion_prediction_turns_across_180_degrees():
    # rz from 175 to -179 deg is a turn of +6 deg: the prediction goes on by half of it (the
    # prediction gain) to -176, not back across the circle (adding raw Euler differences
    # predicted -179 - 0.5 * 354 = 2 deg, a hand turned half a circle)
    with Tracker(K) as tr:
        last = Pose([0.0, 0.0, -0.5], np.radians([5.0, -3.0, -179.0]), np.zeros(len(ANGLE_NAMES)))
        tr._previous = Pose(last.palm_center, np.radians([5.0, -3.0, 175.0]), last.angles)
        tr._pose = last
        p = tr._predicted()
    rz = np.degrees(p.rotation[2])
    turn = (rz - (-179.0) + 180.0) % 360.0 - 180.0
    assert abs(turn - 3.0) < 0.3, rz
    assert abs(np.degrees(p.rotation[0]) - 5.0) < 0.3 and abs(np.degrees(p.rotation[1]) + 3.0) < 0.3


@pytest.mark.slow
def test_a_real_hand_held_still_keeps_its_fingertips():
    """A real SR305 frame shown 30 times at 30 fps, as a hand held still, and again sliding
    1 px a frame: the start finds the tips, and the tracked frames must keep them. The stages'
    pose goes where the labels, parsed against the last pose, lead, and on these frames it
    walked away (rz a few degrees a frame, the fingers' spread making up for it) while the fit
    still said ok: over the last 10 frames of frames 3, 4, 5 and 7, held still, 25 % of the
    annotated tips stayed within 15 px on one machine and 45 % on another. The loop is chaotic
    at the level of rounding (the same code kept 95 % on one machine, 74 % on another), so
    both showings count: with the motion's prediction refined and the detected tips held in
    the image, 92 % still and 83 % sliding on one build, 86.5 % and 79 % on the same method
    with its inner loops compiled (restarts 1 and 2: frame 3's start has its model forearm
    turned from the detected one by more than the cut test allows). The cut test now needs
    both detected directions of the forearm to turn (PoseEstimator.forearm_turn): 86.5 % and
    80.5 %, no restarts. With the SR305's 640 x 480 frames binned to 320 x 240
    (tracker.clean.reduce_depth) instead of subsampled: 88 % and 85.5 %, no restarts (with
    the forearm's principal axis alone, frame 7 sliding restarted on every other frame, the
    axis swinging by 74 deg between frames of a body's edge beside the forearm).

    Over all 8 frames the model still walked off (84 % still, 82 % sliding): the refinements
    of a tracked frame drift a few pixels a frame from a pose that fits better by the score
    that chooses among them. The last pose itself, unrefined, is now a candidate too
    (TrackerConfig.keep_last): 100 % and 93 %, no restarts."""
    from tests.conftest import REAL_DATA
    from tracker.bench_real import held_still

    runs = [held_still(REAL_DATA / "sr305-open-hand", shift_px=s) for s in (0, 1)]
    for res in runs:
        assert res["frames"] == 8 and res["first_pct"] == 100.0, runs
    assert sum(r["restarts"] for r in runs) <= 3, runs
    assert np.mean([r["last_pct"] for r in runs]) >= 90.0, runs


def test_a_tracked_hand_takes_the_pieces_its_model_covers():
    """A finger seen past another one, more than a depth step (25 mm) behind it, is an object of
    its own to the detector (a palm tilted away: on the tilted single-finger cell the middle's
    tip, 55 pixels, for 15 frames, which the search then folded). On a tracked frame the hand's
    points take the pieces the reference model's fingers cover at their depth, or within 4 px
    of them; not a piece at their pixels 150 mm behind them (a body), nor the rest of a large
    piece."""
    from tracker.detect import Detection
    from tracker.model import LABELS
    from tracker.render import Rendering

    d = np.zeros((K.height, K.width), np.float32)
    d[100:160, 100:140] = 500.0                          # the detected hand
    d[80:90, 110:115] = 540.0                            # a fingertip 40 mm behind it
    d[80:90, 130:135] = 650.0                            # a body seen 150 mm behind the finger
    d[60:75, 150:250] = 540.0                            # a large piece, half under a finger
    obj = d == 500.0
    det = Detection(True, mask=obj, object_mask=obj, palm_center=np.array([0.0, 0.0, -0.5]))
    labels = np.zeros(d.shape, np.uint8)
    ref_depth = np.zeros(d.shape, np.float32)
    labels[78:100, 108:117], ref_depth[78:100, 108:117] = LABELS["middle"], 545.0   # 2 px short
    labels[78:100, 128:137], ref_depth[78:100, 128:137] = LABELS["ring"], 500.0
    labels[58:77, 150:200], ref_depth[58:77, 150:200] = LABELS["index"], 540.0
    ref = Rendering(ref_depth, labels, np.zeros((0, 3)), np.zeros((0, 2), int))
    with Tracker(K) as tr:
        plain = tr.hand_points(det, d).mask
        joined = tr.hand_points(det, d, ref).mask
    assert not plain[80:90, 110:115].any()
    assert joined[80:90, 110:115].all()                  # the fingertip piece, whole
    assert not joined[80:90, 130:135].any()              # the body behind
    assert joined[60:75, 150:200].all()                  # 1500 px: only its readings the model
    assert not joined[60:75, 210:250].any()              # covers (within 4 px) are taken


def test_a_recovery_forgets_the_motion_before_it():
    """A recovery (the fit bad for HypothesisConfig.recover_after frames, then the start's
    candidates) replaces a pose that was wrong: the next frame's prediction must not move on
    by the jump from it (before, it did: on a real open hand held still, the frame after a
    recovery that had found every tip within 10 px lost them all, 35 to 82 px off)."""
    poses = sequence_poses("abduction")[:10]
    rng = np.random.default_rng(1)
    with Renderer(K, HandModel(), background_mm=BACKGROUND_MM) as scene, Tracker(K) as tr:
        depth = [KinectNoise().apply(scene.render(p, with_points=False).depth_mm, rng) for p in poses]
        for d in depth[:8]:
            tr.update(d)
        tr._bad = tr.config.hypotheses.recover_after      # as after that many bad frames
        s = tr.update(depth[8])
        assert s.start is not None and not s.initialized  # a recovery, not a first start
        p = tr._predicted()
        assert np.allclose(p.palm_center, s.pose.palm_center) and np.allclose(p.rotation, s.pose.rotation)
        s = tr.update(depth[9])
        assert np.degrees(np.abs(s.pose.angles - poses[9].angles)).mean() < 3.0
