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


# --------------------------------------------------------------------------- camera noise models

from tracker.noise import (MODELS, SR305Noise, ToFNoise, camera_of, noise_model,  # noqa: E402
                           projector_shadow)


@pytest.mark.parametrize("name, size, f, unit", [("none", (320, 240), 285.0, 1.0),
                                                 ("kinect", (320, 240), 285.0, 1.0),
                                                 ("tof", (512, 424), 365.0, 1.0),
                                                 ("sr305", (640, 480), 476.007, 0.125)])
def test_noise_model_cameras(tmp_path, name, size, f, unit):
    K = camera_of(name)
    assert (K.width, K.height) == size and K.fx == K.fy == pytest.approx(f)
    assert abs(K.cx - (size[0] - 1) / 2) < 8 and abs(K.cy - (size[1] - 1) / 2) < 8
    out = render_sequence(sequence_poses("abduction")[:2], tmp_path / name, noise=name)
    rec = RecordingReader(out)
    assert (rec.meta.width, rec.meta.height) == size and rec.depth_raw(0).shape == size[::-1]
    assert rec.intrinsics == K and rec.meta.depth_unit_mm == unit and rec.meta.extra["noise"] == name
    lab = rec.labels(0)
    gt = rec.ground_truth()[0]
    u, v = np.round(gt["fingertips_px"]["middle"]).astype(int)     # the truth at this camera
    assert np.any(lab[v - 1:v + 2, u - 1:u + 2] == FINGER_LABEL["middle"])
    # the hand's image scales with the focal length
    assert (lab > 0).sum() == pytest.approx(7000 * (f / 285.0) ** 2, rel=0.35)


def test_noise_models_deterministic_with_seed(renderer):
    depth = renderer.render(sequence_poses("grasp")[60], with_points=False).depth_mm
    for name in MODELS:
        model = noise_model(name)
        d = np.asarray(depth if name == "kinect" else
                       np.kron(depth, np.ones((2, 2), np.float32))[:model.camera.height, :model.camera.width])
        a, b = (model.apply(d, np.random.default_rng(5)) for _ in range(2))
        c = model.apply(d, np.random.default_rng(6))
        assert np.array_equal(a, b), name
        assert not np.array_equal(a, c), name


def _step_scene(near_mm: float, far_mm: float, shape=(424, 512), cols=(150, 350)) -> np.ndarray:
    d = np.full(shape, far_mm, np.float32)
    d[100:320, cols[0]:cols[1]] = near_mm
    return d


def test_tof_flying_pixels_and_range_noise():
    m = ToFNoise()
    d = _step_scene(600.0, 1500.0)
    out = m.apply(d, np.random.default_rng(0))
    between = (out > 620) & (out < 1480)                 # neither surface: a mixed reading
    edge = np.zeros(d.shape, bool)
    edge[100:320, [149, 150, 349, 350]] = True            # the pixels on both sides of the edges
    edge[[99, 100, 319, 320], 150:350] = True
    assert not between[~edge].any()                      # only at the edges
    share = between[edge].mean()
    assert 0.25 < share < 0.8                            # a realistic share of the edge pixels
    assert np.all(np.diff(np.sort(out[between])) >= 0)   # (and spread between the surfaces)
    assert np.ptp(out[between]) > 300
    near, far = out[120:300, 170:330], out[120:300, 380:500]
    assert 1.2 < near[near > 0].std() < 1.8              # 1.5 mm at 0.6 m
    assert far[far > 0].std() > 1.3 * near[near > 0].std()  # growing with distance
    assert np.all(np.mod(out, 1.0) == 0)                 # whole millimetres
    assert (out[~edge] == 0).mean() < 0.002              # few holes


def test_sr305_shadow_quantization_and_range():
    m = SR305Noise()
    d = _step_scene(550.0, 850.0, shape=(480, 640), cols=(200, 400))
    shadow = projector_shadow(d, m.camera.fx, m.baseline_m)
    width = m.camera.fx * m.baseline_m * 1e3 * (1 / 550.0 - 1 / 850.0)     # 14.7 px
    rows = shadow[150:300]
    assert not rows[:, :400].any() and rows[:, 400:].any()                  # right of the near edge only
    assert abs(rows.sum(1).mean() - width) <= 1.0
    out = m.apply(d, np.random.default_rng(0))
    assert np.all(out[150:300, 400:400 + int(width)] == 0)                  # the shadow has no reading
    assert np.all(np.mod(out, 0.125) == 0) and len(np.unique(out[out > 0])) > 20   # 0.125 mm steps
    left = (out[150:300, 190:210] == 0).sum(1)                              # the other edge: a ragged gap
    assert 1.0 < left.mean() < 7.0 and left.std() > 0.3
    plate = out[150:300, 220:380]
    assert (plate == 0).mean() < 0.01                                       # few holes inside
    assert plate[plate > 0].std() < 0.3                                     # low axial noise
    far = m.apply(np.full((480, 640), 2000.0, np.float32), np.random.default_rng(0))
    assert not far.any()                                                    # beyond 1.5 m: none


def test_sr305_statistics_match_the_real_frames():
    """The README's "Camera noise models" table: the real SR305 frames and the model, measured
    alike (scripts/measure_noise.py), within bounds around what the real frames show."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import measure_noise as mn

    real = mn.measure_recording(mn.REAL[0])
    assert real["shadow_side"] == "right"
    assert 15 < real["gap_right_px"][1] < 21 and 3 < real["gap_left_px"][1] < 6
    assert 45 < real["baseline_mm"] < 60 and 0.1 < real["interior_holes_pct"] < 0.3
    syn = mn.measure_synthetic("sr305", real["palm_depth_mm"], real["z_bg_mm"], frames=16)
    assert syn["shadow_side"] == "right"
    assert 9 < syn["gap_right_px"][1] < 19                  # real: 9.4 (gestures) to 18.3
    assert 3 < syn["gap_left_px"][1] < 7                    # real: 4.4
    assert 3 < syn["gap_vertical_px"][1] < 9                # real: 6.6 to 8.1
    assert 35 < syn["baseline_mm"] < 55                     # real: 38.5 to 52.8
    assert 0.05 < syn["interior_holes_pct"] < 0.6           # real: 0.18 to 0.26
    assert 0.03 < syn["palm_residual_3x3_mm"] < 0.06        # real: 0.042 to 0.043
    assert 0.06 < syn["palm_residual_9x9_mm"] < 0.2         # real: 0.10 to 0.18
