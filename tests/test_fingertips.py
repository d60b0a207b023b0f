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
