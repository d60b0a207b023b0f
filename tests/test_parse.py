import numpy as np
import pytest

from tracker.detect import HandDetector
from tracker.model import HandModel, HandShape
from tracker.parse import (HandParser, MODES, icp, kabsch, labeling_accuracy, sign_vectors)
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, sequence_poses
from scipy.spatial import cKDTree


def test_sign_vectors_eq3():
    line = np.array([[10.0, 0.0, 10.0, 20.0]])              # vertical segment u = 10, v 0..20
    px = np.array([[5.0, 10.0], [15.0, 10.0], [15.0, 60.0], [10.0, 5.0]])
    s = sign_vectors(px, line, margin=0.25)
    assert s[0, 0] == -s[1, 0] != 0                          # opposite sides, opposite signs
    assert s[2, 0] == 0                                      # beyond the segment's span
    assert s[3, 0] == 0                                      # on the line
    # eq. (4): the distance counts the lines that separate two pixels
    assert np.abs(s[0] - s[1]).sum() == 2 and np.abs(s[1] - s[1]).sum() == 0


def test_icp_recovers_a_rigid_motion():
    rng = np.random.default_rng(0)
    dst = rng.normal(size=(800, 3)) * [0.04, 0.08, 0.01]
    a = np.radians(6)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    t = np.array([0.006, -0.004, 0.003])
    src = (dst - t) @ R                                       # so that R src + t = dst
    R1, t1 = kabsch(src, dst)
    assert np.allclose(R1, R, atol=1e-9) and np.allclose(t1, t, atol=1e-9)
    R2, t2 = icp(src, cKDTree(dst), dst, iterations=30, max_pair=0.05)
    assert np.abs(src @ R2.T + t2 - dst).max() < 1e-3


@pytest.fixture(scope="module")
def frames(K):
    """Noisy frames of the grasp sequence with their truth and the previous true pose."""
    model = HandModel()
    rng = np.random.default_rng(2)
    out = []
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        det = HandDetector(K)
        poses = sequence_poses("grasp")
        for i in range(1, 120):
            truth = r.render(poses[i], with_points=False)
            depth = KinectNoise().apply(truth.depth_mm, rng)
            d = det.detect(depth)
            if i % 12 == 0:
                out.append((d, poses[i - 1], truth.labels, depth))
    return out


def test_parsing_accuracy_and_shape(K, frames):
    parser = HandParser(K, HandModel())
    acc = {m: [] for m in MODES}
    for d, ref, truth, depth in frames:
        assert d.found
        ctx = parser.prepare(d, ref)
        assert len(ctx.lines) >= 4                           # finger edges were found
        for m in MODES:
            p = parser.classify(ctx, m)
            assert np.all(p.labels[~d.mask] == 0)
            assert np.all((p.labels[d.mask] >= 1) & (p.labels[d.mask] <= 7))
            acc[m].append(labeling_accuracy(p.labels, truth, depth))
    parser.close()
    # the paper's Table 1 gives 71.2 % on the grasp sequence
    assert np.mean(acc["paper"]) > 0.85 and np.mean(acc["no-df"]) > 0.85
    assert np.mean(acc["ours"]) > 0.93
    with pytest.raises(ValueError, match="unknown parsing mode"):
        parser.classify(ctx, "magic")


def test_left_hand_parsing(K):
    model = HandModel(HandShape(hand="left"))
    parser = HandParser(K, model)
    rng = np.random.default_rng(5)
    poses = sequence_poses("abduction")
    accs = []
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        det = HandDetector(K)
        for i in range(1, 60):
            truth = r.render(poses[i], with_points=False)
            depth = KinectNoise().apply(truth.depth_mm, rng)
            d = det.detect(depth)
            if i % 10 == 0:
                assert d.found
                accs.append(labeling_accuracy(parser.parse(d, poses[i - 1], "paper").labels,
                                              truth.labels, depth))
    parser.close()
    assert np.mean(accs) > 0.9


def test_accuracy_counts_left_out_pixels_as_wrong():
    truth = np.zeros((4, 4), np.uint8)
    truth[1:3, 1:3] = 3
    pred = truth.copy()
    pred[1, 1] = 0                                            # left out of the detected hand
    assert labeling_accuracy(pred, truth, np.ones((4, 4))) == 0.75
    assert labeling_accuracy(pred, truth, np.where(pred > 0, 1.0, 0.0)) == 1.0  # no reading
