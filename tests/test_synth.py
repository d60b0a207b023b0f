import json
import subprocess
import sys

import numpy as np
import pytest

from tracker.camera import project
from tracker.io import RecordingReader
from tracker.model import ANGLE_INDEX, FINGER_LABEL, FINGERS, HandShape, load_table
from tracker.synth import KinectNoise, SEQUENCES, render_sequence, sequence_poses

from .conftest import ROOT


@pytest.mark.parametrize("name", SEQUENCES)
def test_sequence_limits_and_smoothness(name, renderer):
    poses = sequence_poses(name)
    assert 200 <= len(poses) <= 400                         # a few hundred frames at 30 fps
    t = load_table()
    A = np.degrees(np.stack([p.angles for p in poses]))
    R = np.degrees(np.stack([p.rotation for p in poses]))
    C = np.stack([p.palm_center for p in poses])
    assert np.all(A >= t.lower_deg - 1e-6) and np.all(A <= t.upper_deg + 1e-6)
    assert np.all(R >= t.global_limits_deg[:, 0] - 1e-6) and np.all(R <= t.global_limits_deg[:, 1] + 1e-6)
    assert np.all((-C[:, 2] > 0.3) & (-C[:, 2] < 0.9))
    # smooth: bounded angular speed and acceleration per frame, no jumps anywhere
    assert np.abs(np.diff(A, axis=0)).max() < 10.0          # < 300 deg/s, a brisk natural flex
    assert np.abs(np.diff(A, 2, axis=0)).max() < 2.0           # no velocity jumps
    assert np.abs(np.diff(R, axis=0)).max() < 4.0
    assert np.abs(np.diff(R, 2, axis=0)).max() < 0.5
    assert np.linalg.norm(np.diff(C, axis=0), axis=1).max() < 0.005
    # a few frames render with the whole hand in view
    for i in (0, len(poses) // 2, len(poses) - 1):
        r = renderer.render(poses[i], with_points=False)
        for label in range(1, 7):
            assert (r.labels == label).sum() > 30, (name, i, label)


def test_sequences_move_what_they_say():
    span = lambda name, angle: np.ptp([np.degrees(p.angles[ANGLE_INDEX[angle]])
                                       for p in sequence_poses(name)])
    assert span("grasp", "middle_pip_flex") > 80 and span("grasp", "index_mcp_flex") > 70
    assert span("abduction", "index_mcp_abd") > 15 and span("abduction", "middle_pip_flex") < 1e-6
    rot = np.degrees(np.stack([p.rotation for p in sequence_poses("rotation")]))
    assert np.all(rot.max(0) > [14, 14, 85]) and np.all(rot.min(0) < [-14, -14, -85])  # eq. (1)
    assert span("rotation", "index_pip_flex") < 1e-6
    # single-finger: never two fingers flexed at once; two-finger: pairs flexed together
    for name, most in (("single-finger", 1), ("two-finger", 2)):
        flexed = np.stack([[np.degrees(p.angles[ANGLE_INDEX[f"{f}_mcp_flex" if f != "thumb" else
                                                             "thumb_cmc_flex"]]) > 15 for f in FINGERS]
                           for p in sequence_poses(name)])
        assert flexed.sum(1).max() == most


def test_noise_model():
    rng = np.random.default_rng(0)
    plane = np.zeros((240, 320), np.float32)
    plane[:, 100:220] = 600.0
    plane[:, 220:] = 1500.0
    noisy = KinectNoise().apply(plane, rng)
    near, far = noisy[:, 110:210], noisy[:, 230:310]
    assert 0.5 < near[near > 0].std() < 3.0                 # ~1 mm at 0.6 m
    assert far[far > 0].std() > 2 * near[near > 0].std()    # noise grows with distance
    assert len(np.unique(near[near > 0].round(3))) < 12      # disparity quantization
    assert np.all(noisy[:, :100] == 0)                       # no reading stays no reading
    edge = noisy[:, [99, 100, 219, 220]]
    assert (edge == 0).mean() > 0.3                          # silhouettes lose pixels
    assert np.all(noisy[:, 220:222] == 0)                    # projector shadow right of the near edge
    assert (noisy[:, 110:210] == 0).mean() < 0.01


@pytest.mark.slow
def test_synth_cli_grasp(tmp_path):
    out = tmp_path / "grasp"
    res = subprocess.run([sys.executable, "-m", "tracker", "synth", "--sequence", "grasp",
                          "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rec = RecordingReader(out)
    assert rec.meta.width == 320 and rec.meta.height == 240 and len(rec) > 200
    gt = rec.ground_truth()
    assert len(gt) == len(rec)
    seen = 0
    for i in range(0, len(rec), 25):
        raw = rec.depth_raw(i)
        assert raw.dtype == np.uint16 and raw.shape == (240, 320)
        d, lab = rec.depth_mm(i), rec.labels(i)
        hand = lab > 0
        assert np.array_equal(hand, (d > 0) & (d < 1900))     # labels = non-background depth
        assert 300 < np.median(d[(lab >= 1) & (lab <= 6)]) < 900
        for f in FINGERS:
            uv = gt[i]["fingertips_px"][f]
            if uv is None:
                continue
            seen += 1
            u, v = np.round(uv).astype(int)
            assert np.any(lab[v - 1:v + 2, u - 1:u + 2] == FINGER_LABEL[f]), (i, f)
            assert np.allclose(project(np.array(gt[i]["fingertips"][f]), rec.intrinsics), uv)
    assert seen > 25
    assert {"palm_center", "global_rotation_deg", "angles_deg", "model_fingertips"} <= set(gt[0])


def test_left_hand_and_scale(tmp_path):
    poses = sequence_poses("abduction")[:3]
    out = render_sequence(poses, tmp_path / "left", shape=HandShape(hand="left", scale=0.9),
                          noise="kinect")
    rec = RecordingReader(out)
    assert rec.meta.hand == "left" and rec.meta.extra["scale"] == 0.9
    g = rec.ground_truth()[0]
    assert g["model_fingertips"]["thumb"][0] < g["palm_center"][0] - 0.03   # left thumb at -x
    lab = rec.labels(0)
    assert (lab == FINGER_LABEL["thumb"]).sum() > 30


def test_user_poses_file(tmp_path):
    poses = tmp_path / "poses.jsonl"
    lines = [{"palm_center": [0, 0, -0.5], "global_rotation_deg": [0, 0, 10 * i],
              "angles_deg": {"index_mcp_flex": 20 * i}} for i in range(3)]
    poses.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    out = tmp_path / "mine"
    res = subprocess.run([sys.executable, "-m", "tracker", "synth", "--poses", str(poses),
                          "--noise", "kinect", "--out", str(out)], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    gt = RecordingReader(out).ground_truth()
    assert [g["angles_deg"]["index_mcp_flex"] for g in gt] == pytest.approx([0, 20, 40])
    assert gt[2]["global_rotation_deg"] == pytest.approx([0, 0, 20])
