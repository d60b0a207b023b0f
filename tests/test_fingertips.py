"""Fingertip localization (section 7): the building blocks, and open hands of both sides.

Work in progress (issue 4): fists and curled fingers still yield knuckle extrema.
"""
import numpy as np
import pytest

from tracker.detect import HandDetector
from tracker.fingertips import FingertipDetector, biquadratic_shrink, hausdorff, k_medoids
from tracker.model import FINGERS, HandModel, HandShape
from tracker.parse import HandParser
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, SPREAD, sequence_poses


def test_biquadratic_shrink():
    d = np.linspace(0, 0.1, 11)
    f = biquadratic_shrink(d, 0.1, 0.3)
    assert f[0] == 1.0 and np.isclose(f[-1], 0.3)
    assert np.all(np.diff(f) <= 0)                      # non-increasing on [0, d_g]


def test_path_distance_and_medoids():
    line = np.stack([np.linspace(0, 0.1, 50), np.zeros(50), np.zeros(50)], 1)
    assert hausdorff(line[:20], line) < 1e-9             # a sub-path is at distance 0
    assert np.isclose(hausdorff(line[:20], line, symmetric=True), 0.1 - line[19, 0])
    from tracker.fingertips import directed_hausdorff_matrix

    paths = [line[:20], line, line + [0, 0.05, 0]]
    H = directed_hausdorff_matrix(paths)
    for a in range(3):
        for b in range(3):
            da = np.linalg.norm(paths[a][:, None] - paths[b][None], axis=2).min(1).max()
            assert np.isclose(H[a, b], da)
    D = np.array([[0, 1, 9, 9], [1, 0, 9, 9], [9, 9, 0, 1], [9, 9, 1, 0]], float)
    c = k_medoids(D, 2)
    assert c[0] == c[1] != c[2] == c[3]


@pytest.mark.parametrize("hand", ["right", "left"])
def test_open_hand_five_tips(K, hand):
    """An open, spread hand with sensor noise: five tips, right names, within 10 mm."""
    model = HandModel(HandShape(hand=hand))
    poses = sequence_poses("abduction")
    spread = [i for i, p in enumerate(poses) if np.allclose(p.angles, SPREAD, atol=1e-3)]
    i = spread[len(spread) // 2]
    rng = np.random.default_rng(4)
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        det = HandDetector(K)
        for j in range(i - 5, i + 1):                     # a few frames to settle the tracking
            d = det.detect(KinectNoise().apply(r.render(poses[j], with_points=False).depth_mm, rng))
    parser = HandParser(K, model)
    labels = parser.parse(d, poses[i - 1], "paper").labels
    parser.close()
    res = FingertipDetector().detect(d, labels)
    truth = model.forward(poses[i]).fingertips
    assert sorted(res.tips) == sorted(FINGERS)
    for k, f in enumerate(FINGERS):
        assert np.linalg.norm(res.tips[f].position - truth[k]) < 0.01, f
        assert 0 < res.tips[f].confidence <= 1


def test_two_fingers_touching_side_by_side(K):
    """Index and middle touching along their length: both tips are found (the case the
    paper's path reweighting exists for); the original extrema of [16] miss the index."""
    from tracker.model import ANGLE_INDEX, Pose, apply_coupling

    model = HandModel()
    p = Pose(palm_center=[0, 0, -0.55])
    for k, v in dict(index_mcp_abd=-6, middle_mcp_abd=3, ring_mcp_flex=85, ring_pip_flex=100,
                     pinky_mcp_flex=85, pinky_pip_flex=100).items():
        p.angles[ANGLE_INDEX[k]] = np.radians(v)
    p.angles = apply_coupling(p.angles)
    truth = model.forward(p).fingertips
    assert np.linalg.norm(truth[1] - truth[2]) < 0.02            # the tips nearly touch
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        depth = KinectNoise().apply(r.render(p, with_points=False).depth_mm, np.random.default_rng(0))
    d = HandDetector(K).detect(depth)
    parser = HandParser(K, model)
    labels = parser.parse(d, p, "paper").labels
    parser.close()
    ftd = FingertipDetector()
    res = ftd.detect(d, labels)
    for k, f in ((1, "index"), (2, "middle")):
        assert f in res.tips and np.linalg.norm(res.tips[f].position - truth[k]) < 0.01, f
    plain = ftd.detect(d, labels, reweight=False)
    assert "index" not in plain.tips or np.linalg.norm(plain.tips["index"].position - truth[1]) > 0.02
