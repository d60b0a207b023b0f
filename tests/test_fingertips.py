"""Fingertip localization (section 7): the building blocks, open hands of both sides, two
fingers side by side, a fist, and the open-hand naming of a start."""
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
    """Index and middle touching along their length, tips 18 mm apart: both tips are found,
    under three draws of the sensor noise (the case the paper's path reweighting exists for);
    the original extrema of [16] miss the index under at least one of them. (With the fingers
    pressed closer, tips 15 mm apart, the reweighted search loses the index too.)"""
    from tracker.model import ANGLE_INDEX, Pose, apply_coupling

    model = HandModel()
    p = Pose(palm_center=[0, 0, -0.55])
    for k, v in dict(index_mcp_abd=-6, middle_mcp_abd=3, ring_mcp_flex=85, ring_pip_flex=100,
                     pinky_mcp_flex=85, pinky_pip_flex=100).items():
        p.angles[ANGLE_INDEX[k]] = np.radians(v)
    p.angles = apply_coupling(p.angles)
    truth = model.forward(p).fingertips
    assert np.linalg.norm(truth[1] - truth[2]) < 0.02            # the tips nearly touch
    parser = HandParser(K, model)
    ftd = FingertipDetector()
    plain_missed = 0
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        for seed in range(3):
            depth = KinectNoise().apply(r.render(p, with_points=False).depth_mm,
                                        np.random.default_rng(seed))
            d = HandDetector(K).detect(depth)
            labels = parser.parse(d, p, "paper").labels
            res = ftd.detect(d, labels)
            for k, f in ((1, "index"), (2, "middle")):
                assert f in res.tips and np.linalg.norm(res.tips[f].position - truth[k]) < 0.01, (seed, f)
            plain = ftd.detect(d, labels, reweight=False)
            plain_missed += "index" not in plain.tips or \
                np.linalg.norm(plain.tips["index"].position - truth[1]) > 0.01
    parser.close()
    assert plain_missed >= 1


def _grid_graph(rng, shape=(12, 14), hole=0.15):
    """A random point cloud on a pixel grid with holes and depth steps, as a PixelGraph."""
    from tracker.graph import point_graph

    v, u = np.nonzero(rng.random(shape) > hole)
    pts = np.stack([u * 0.002, v * 0.002, 0.5 + 0.004 * rng.standard_normal(len(u))], 1)
    return point_graph(np.stack([v, u], 1), pts, shape, 0.006)


def test_point_graph_edges():
    """Every 8-neighbour pair closer than tau once, with its 3D length; the table holds each
    edge both ways."""
    from tracker.graph import OFFSETS_8

    g = _grid_graph(np.random.default_rng(0))
    pairs = set()
    for a, b in zip(g.i, g.j):
        pairs.add((min(a, b), max(a, b)))
    expect = set()
    where = {tuple(p): k for k, p in enumerate(g.pixels)}
    for a, (v, u) in enumerate(g.pixels):
        for dv, du in OFFSETS_8:
            b = where.get((v + dv, u + du))
            if b is not None and np.linalg.norm(g.points[a] - g.points[b]) + 1e-6 < 0.006:
                expect.add((min(a, b), max(a, b)))
    assert pairs == expect and len(pairs) == len(g.i)
    assert np.allclose(g.length, np.linalg.norm(g.points[g.i] - g.points[g.j], axis=1) + 1e-6)
    nb, L = g.neighbours, g.lengths8
    for k in range(8):
        ok = nb[:, k] >= 0
        assert np.array_equal(nb[nb[ok, k], 7 - k], np.flatnonzero(ok))
        assert np.allclose(L[nb[ok, k], 7 - k], L[ok, k])


def test_search_graph_matches_dijkstra():
    """The in-place reweighted search graph gives scipy's undirected Dijkstra distances on the
    same weights, with shortcuts and added edges."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    from tracker.graph import SearchGraph

    rng = np.random.default_rng(1)
    g = _grid_graph(rng)
    n = len(g.pixels)
    w8 = g.lengths8 * np.where(rng.random(g.lengths8.shape) < 0.2, 10.0, 1.0)
    w8 = np.minimum(w8, w8[np.maximum(g.neighbours, 0), 7 - np.arange(8)])   # symmetric
    src = n // 2
    sg = SearchGraph(g.neighbours, w8, src)
    extra = (np.array([0, 5]), np.array([n - 1, n - 7]), np.array([0.01, 0.02]))
    sg.add_edges(*extra)
    I, J, W = [], [], []
    for k in range(8):
        ok = g.neighbours[:, k] >= 0
        I += list(np.flatnonzero(ok)); J += list(g.neighbours[ok, k]); W += list(w8[ok, k])
    a, b, w = extra
    I, J, W = np.r_[I, a, b], np.r_[J, b, a], np.r_[W, w, w]
    shortcuts = {}
    for it in range(4):
        d, pred = sg.search()
        m = sp.coo_matrix((W, (I, J)), shape=(n + 1, n + 1)).tolil()
        for t, w in shortcuts.items():
            m[n, t] = w
        m[n, src] = 1e-12
        ref = dijkstra(m.tocsr(), directed=True, indices=n)[:-1]
        finite = np.isfinite(ref)
        assert np.array_equal(finite, np.isfinite(d)) and np.allclose(d[finite], ref[finite])
        c = int(np.argmax(np.where(np.isfinite(d), d, -1)))
        path = sg.path(pred, c)
        assert path[0] == src and path[-1] == c
        sg.add_shortcut(c, 0.6 * d[c])
        shortcuts[c] = min(shortcuts.get(c, np.inf), 0.6 * d[c])
        fs = np.ones(n)
        fs[path] = np.linspace(1.0, 0.3, len(path))
        sg.scale_incident(fs, path)
        W = W * np.minimum(fs[I], fs[J])


def test_passes_stop_once_every_finger_is_named(K):
    """K >= min_passes, and no more passes once the five fingers have a named candidate."""
    from tracker.config import FingertipConfig

    model = HandModel()
    poses = sequence_poses("abduction")
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        det = HandDetector(K)
        for p in poses[:4]:
            d = det.detect(r.render(p, with_points=False).depth_mm)
    parser = HandParser(K, model)
    labels = parser.parse(d, poses[2], "paper").labels
    parser.close()
    res = FingertipDetector(FingertipConfig(min_passes=5, passes=10)).detect(d, labels)
    names = [c.finger for c in res.candidates]
    assert 5 <= len(names) <= 10
    if len(names) < 10:
        assert len(set(names) - {None}) == 5 and len(set(names[:-1]) - {None}) < 5
    fixed = FingertipDetector(FingertipConfig(min_passes=10, passes=10)).detect(d, labels)
    assert len(fixed.candidates) == 10
    assert [c.vertex for c in fixed.candidates[:len(names)]] == [c.vertex for c in res.candidates]


@pytest.mark.parametrize("hand, rz_deg", [("right", 0), ("right", 130), ("left", -70), ("left", 180)])
def test_open_hand_tips_named_by_their_order(K, hand, rz_deg):
    """At a start, an open spread hand's tips are named by their order around the palm,
    without parsing labels: any in-plane turn, either hand; a fist gives none."""
    from tracker.open_hand import open_hand_fingertips, open_hand_pose
    from tracker.model import Pose

    model = HandModel(HandShape(hand=hand))
    p = Pose(palm_center=[0.0, 0.02, -0.5], rotation=np.radians([5.0, -8.0, rz_deg]), angles=SPREAD)
    truth = model.forward(p).fingertips
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        depth = KinectNoise().apply(r.render(p, with_points=False).depth_mm, np.random.default_rng(1))
        fist = Pose(palm_center=p.palm_center, rotation=p.rotation,
                    angles=sequence_poses("grasp")[len(sequence_poses("grasp")) // 2].angles)
        fist_depth = r.render(fist, with_points=False).depth_mm
    det = HandDetector(K).detect(depth)
    tips = open_hand_fingertips(det, K.fx)
    assert tips is not None and sorted(tips) == sorted(FINGERS)
    for k, f in enumerate(FINGERS):
        assert np.linalg.norm(tips[f].position - truth[k]) < 0.012, f
    start = open_hand_pose(tips, det, model, np.array([[-15, 15], [-15, 15], [-180, 180.0]]))
    turn = np.degrees(np.angle(np.exp(1j * (start.rotation[2] - p.rotation[2]))))
    assert abs(turn) < 8
    assert open_hand_fingertips(HandDetector(K).detect(fist_depth), K.fx) is None


@pytest.mark.parametrize("sequence", ["grasp", "grasp-rotation"])
def test_a_fist_shows_no_fingertip_but_the_thumb(K, sequence):
    """A full fist, parsed against the previous pose: the curled fingers' knuckles are
    extrema, but the finger-end test rejects them; only the thumb (visible) may be found. Of
    the fist frames, at most 1 in 5 may still show a finger's tip (measured: 3 of 72 in grasp,
    10 of 63 in grasp-rotation, mostly the middle finger's knuckle),
    against most frames without the test (70 of 72, 51 of 63). The thumb's tip itself is not
    checked: on about a third of fist frames a strip of pixels along the index finger is
    labelled thumb and its end is taken for the tip."""
    from tracker.synth import FIST

    model = HandModel()
    poses = sequence_poses(sequence)
    fist = [i for i, p in enumerate(poses) if np.allclose(p.angles, FIST, atol=np.radians(2))]
    picked = fist
    parser = HandParser(K, model)
    ftd = FingertipDetector(model=model)
    with_finger, knuckles = [], 0
    with Renderer(K, model, background_mm=BACKGROUND_MM) as r:
        for i in picked:
            depth = KinectNoise().apply(r.render(poses[i], with_points=False).depth_mm,
                                        np.random.default_rng(i))
            det = HandDetector(K).detect(depth)
            parsing = parser.parse(det, poses[i - 1], "paper")
            bases = model.finger_bases(parsing.context.pose)
            res = ftd.detect(det, parsing.labels, bases=bases)
            if set(res.tips) - {"thumb"}:
                with_finger.append(i)
            knuckles += bool(set(ftd.detect(det, parsing.labels).tips) - {"thumb"})
    parser.close()
    assert len(with_finger) <= 0.2 * len(picked), f"fist frames with a finger's tip: {with_finger}"
    assert knuckles >= 0.7 * len(picked)       # the case is real: knuckles without the test
