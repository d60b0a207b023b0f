"""Whole-pose refinement (tracker.refine), start candidates (tracker.hypotheses), the hand's
shape (tracker.shape)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.camera import Intrinsics
from tracker.fit import region_points
from tracker.hypotheses import start_poses
from tracker.model import ANGLE_INDEX, FINGER_ANGLE_INDEX, HandModel, HandShape, Pose, euler_to_matrix
from tracker.refine import N_PARAMS, FrameData, PoseRefiner
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, sequence_poses

K = Intrinsics.kinect_qvga()


def _bent(pose: Pose) -> Pose:
    p = pose.copy()
    p.angles[ANGLE_INDEX["wrist_flex"]], p.angles[ANGLE_INDEX["wrist_dev"]] = 0.3, -0.2
    return p


def _bent_grasp(hand: str):
    """A refiner of the model hand, a grasp pose with a bent wrist, and its kinematics."""
    ref = PoseRefiner(HandModel(HandShape(hand=hand)))
    pose = _bent(sequence_poses("grasp")[60])
    return ref, pose, ref.model.forward(pose)


def _finite_differences(ref: PoseRefiner, pose: Pose, value, step: float = 1e-6):
    """(value(pose moved by ``step`` along parameter j) - value(pose)) / step, for every j."""
    v0 = value(ref.model.forward(pose))
    for j in range(N_PARAMS):
        d = np.zeros(N_PARAMS)
        d[j] = step
        yield j, (value(ref.model.forward(ref._step(pose, d))) - v0) / step


@pytest.mark.parametrize("hand", ["right", "left"])
def test_twists_are_the_derivatives_of_the_skin(hand):
    # every parameter's analytic d x / d theta against finite differences of the posed
    # skin samples: global, coupled finger angles, wrist; mirrored hands too
    ref, pose, kin = _bent_grasp(hand)
    W, V = ref.twists(pose, kin)
    S, Sb = ref._samples

    def skin(k):
        return np.einsum("nij,nj->ni", k.bones[Sb, :3, :3], S) + k.bones[Sb, :3, 3]

    x0 = skin(kin)
    J = np.stack([ref._rows(W, V, Sb, x0, np.tile(np.eye(3)[k], (len(x0), 1))) for k in range(3)], -1)
    for j, dx in _finite_differences(ref, pose, skin):
        assert np.abs(dx - J[:, j]).max() < 1e-5, f"parameter {j}"


@pytest.mark.parametrize("hand", ["right", "left"])
def test_shape_rows_are_the_derivatives_of_the_distances_to_the_skin(hand):
    """Each shape unknown's row (scale, the five finger factors, thickness, palm width)
    against finite differences of points' distances to the skin of the model rebuilt with that
    unknown changed by 1e-4 (relative), points 2 mm about the skin, those whose nearest piece
    stays the same: median error under 15 % of the rows' median size (measured 0 to 9 %, the
    thumb's length the most; the tip caps' thickening is taken as radial only, and the palm's
    distances come from a grid)."""
    from dataclasses import replace

    from tracker.model import FINGERS

    base = HandShape(hand=hand, scale=1.05, finger_scale=(("index", 1.04),), finger_thickness=0.95,
                     palm_width=1.03)
    ref = PoseRefiner(HandModel(base))
    pose = _bent(sequence_poses("grasp")[60])
    kin = ref.model.forward(pose)
    S, Sb = ref._samples
    x = np.einsum("nij,nj->ni", kin.bones[Sb, :3, :3], S) + kin.bones[Sb, :3, 3]
    p = x + np.random.default_rng(0).normal(0, 0.002, x.shape)
    r0, n0, b0 = ref.skin.nearest(p, kin)
    J = ref._shape_rows(pose, kin, b0, p - r0[:, None] * n0, -n0)
    eps = 1e-4
    k = dict(base.finger_scale)
    changed = [replace(base, scale=base.scale * (1 + eps))]
    changed += [replace(base, finger_scale=tuple({**k, f: k.get(f, 1.0) * (1 + eps)}.items())) for f in FINGERS]
    changed += [replace(base, finger_thickness=base.finger_thickness * (1 + eps)),
                replace(base, palm_width=base.palm_width * (1 + eps))]
    for j, shape in enumerate(changed):
        other = PoseRefiner(HandModel(shape))
        r1, _, b1 = other.skin.nearest(p, other.model.forward(pose))
        on = (b1 == b0) & (np.abs(J[:, j]) > 1e-9)
        assert on.sum() > 30, j
        err = np.abs((r1 - r0) / eps - J[:, j])[on]
        assert np.median(err) < 0.15 * np.median(np.abs(J[on, j])), (j, np.median(err))


@pytest.mark.parametrize("hand", ["right", "left"])
def test_image_tip_rows_are_the_derivatives_of_their_residuals(hand):
    # the tracked frames' tip term: the model tip's pixel offset from a detected tip, in
    # metres at its depth, less the dead zone; its analytic row against finite differences
    ref, pose, kin = _bent_grasp(hand)
    tips = {f: kin.fingertips[i] + [0.012, -0.008 * i, 0.03] for i, f in enumerate(("thumb", "index", "middle",
                                                                                   "ring", "pinky"))}
    (bones, x, a, r), = ref._image_tip_blocks(kin, tips, K)
    assert len(r) == 5 and (r > 0).all()
    J = ref._rows(*ref.twists(pose, kin), bones, x, a)
    for j, dr in _finite_differences(ref, pose, lambda k: ref._image_tip_blocks(k, tips, K)[0][3]):
        assert np.abs(dr - J[:, j]).max() < 1e-4 * max(1.0, np.abs(J[:, j]).max()), f"parameter {j}"
    # inside the dead zone a tip adds nothing
    assert ref._image_tip_blocks(kin, {"index": kin.fingertips[1] + [0.001, 0.0, 0.02]}, K) == []


def _frame(pose, hand="right", noise=True, scale=1.0):
    m = HandModel(HandShape(hand=hand, scale=scale))
    with Renderer(K, m, background_mm=BACKGROUND_MM) as r:
        depth = r.render(pose, with_points=False).depth_mm
    if noise:
        depth = KinectNoise().apply(depth, np.random.default_rng(0))
    hand_pts = region_points(depth, (depth > 0) & (depth < BACKGROUND_MM - 100), K, pose.palm_center, 0.2)
    return FrameData.build(hand_pts, K, 400, slack_px=1)


def _errors(a: Pose, b: Pose):
    local = np.degrees(np.abs(a.angles - b.angles)[FINGER_ANGLE_INDEX]).mean()
    palm = np.linalg.norm(a.palm_center - b.palm_center) * 1e3
    R = euler_to_matrix(*a.rotation).T @ euler_to_matrix(*b.rotation)
    rot = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    return local, palm, rot


@pytest.mark.parametrize("hand", ["right", "left"])
def test_refinement_recovers_a_perturbed_pose(hand):
    """From about 5 mm, 3 degrees of rotation and 4 degrees on each finger angle off (what the
    paper's stages leave on a tracked frame), on a noisy frame with a bent wrist: back to the
    truth within about a degree and a millimetre. The thumb, lying along the palm, can stop in
    a local minimum that costs a few degrees (one frame of the six here: 3.8 deg, the palm 1.8
    mm and 1.6 deg off with it), so the medians are held tight and the worst loosely."""
    m = HandModel(HandShape(hand=hand))
    ref = PoseRefiner(m)
    rng = np.random.default_rng(3)
    errs = []
    for i in (20, 90, 150):
        truth = _bent(sequence_poses("grasp")[i])
        data = _frame(truth, hand)
        start = truth.copy()
        start.palm_center = truth.palm_center + rng.normal(0, 0.003, 3)
        start.rotation = truth.rotation + np.radians(rng.normal(0, 2, 3))
        ch = ref.chains
        start.angles = ch.angles_of(np.clip(ch.free_of(truth.angles) + np.radians(rng.normal(0, 4, (5, 3))),
                                            ch.lo, ch.hi), truth.angles)
        got = ref.refine(start, data, iterations=12).pose
        errs.append(_errors(got, truth))
    local, palm, rot = np.array(errs).T
    assert np.median(local) < 1.8 and local.max() < 5.0, local
    assert np.median(palm) < 1.0 and palm.max() < 3.0, palm
    assert np.median(rot) < 0.8 and rot.max() < 2.5, rot


def test_finger_search_folds_a_folded_finger():
    # the truth has the ring and pinky folded; the start has every finger straight (an open
    # hand's guess): the grid search folds those two and leaves the others straight
    truth = sequence_poses("single-finger")[0].copy()
    ch = PoseRefiner(HandModel()).chains
    free = ch.free_of(truth.angles)
    free[3:5, 0], free[3:5, 2] = np.radians(80), np.radians(90)
    truth.angles = ch.angles_of(free, truth.angles)
    data = _frame(truth)
    ref = PoseRefiner(HandModel())
    start = truth.copy()
    start.angles = ch.angles_of(np.zeros((5, 3)), truth.angles)
    got = ch.free_of(ref.finger_search(start, data).angles)
    assert np.degrees(got[3:5, [0, 2]]).min() > 45.0
    assert np.degrees(got[1:3, [0, 2]]).max() < 20.0


def test_start_candidates():
    base = sequence_poses("rotation")[0]
    cands = dict(start_poses(base, HandModel(), others={"previous": base}))
    assert {"stages", "previous", "back"} <= set(cands) and any(n.startswith("curl") for n in cands)
    # the back of the hand faces the camera: the palm normal (hand +z) turned over
    n0 = euler_to_matrix(*base.rotation)[:, 2]
    nb = euler_to_matrix(*cands["back"].rotation)[:, 2]
    assert n0 @ nb < -0.99
    assert all(np.allclose(p.palm_center, base.palm_center) for p in cands.values())


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.88, 1.12])
def test_tracker_estimates_the_hand_scale(scale):
    """A hand 12 % smaller or larger than the model, tracked with noise, never told: the
    estimated scale within 2 % after 60 frames (measured 0.875 and 1.118), the finger factors
    within 3 % of 1, and the pose then as good as the nominal hand's."""
    from tracker.pipeline import Tracker

    poses = sequence_poses("single-finger")[:70]
    m = HandModel(HandShape(scale=scale))
    rng = np.random.default_rng(1)
    errs = []
    with Renderer(K, m, background_mm=BACKGROUND_MM) as r, Tracker(K) as tr:
        for i, p in enumerate(poses):
            s = tr.update(KinectNoise().apply(r.render(p, with_points=False).depth_mm, rng))
            if i >= 60:
                errs.append(np.degrees(np.abs(s.pose.angles - p.angles)[FINGER_ANGLE_INDEX]).mean())
        shape = tr.model.shape
    assert abs(shape.scale / scale - 1) < 0.02, shape
    assert all(abs(k - 1) < 0.03 for _, k in shape.finger_scale), shape
    assert np.mean(errs) < 2.0
    assert s.to_json()["hand_shape"]["scale"] == pytest.approx(shape.scale)


@pytest.mark.slow
def test_tracker_estimates_thicker_fingers_when_asked():
    """A hand as long as the model's, its fingers 20 % thicker (bench variation's build), never
    told: with the build's estimate on (ShapeConfig), the thickness comes within 6 % of the
    truth after 90 frames (measured 1.17 after 150) and the palm's width stays within 4 % of 1;
    by default it is not estimated."""
    from tracker.bench_variation import Cell
    from tracker.config import TrackerConfig
    from tracker.pipeline import Tracker

    cell = Cell("single-finger", "build", finger_radii=1.2)
    rng = np.random.default_rng(1)
    with Renderer(K, HandModel(cell.shape, cell.table), background_mm=BACKGROUND_MM) as r:
        depths = [KinectNoise().apply(r.render(p, with_points=False).depth_mm, rng) for p in cell.poses(90)]
    on = TrackerConfig().estimating_build()
    with Tracker(K, config=on) as tr:
        for i, d in enumerate(depths):
            s = tr.update(d, t=i / 30)
    assert abs(s.shape.finger_thickness / 1.2 - 1) < 0.06 and abs(s.shape.palm_width - 1) < 0.04, s.shape
    assert s.to_json()["hand_shape"]["finger_thickness"] == pytest.approx(s.shape.finger_thickness)
    with Tracker(K) as tr:
        for i, d in enumerate(depths[:40]):
            s = tr.update(d, t=i / 30)
    assert s.shape.finger_thickness == 1.0 and s.shape.palm_width == 1.0


def test_the_shape_prior_counts_once_a_window_not_once_a_frame():
    """Frames whose energy is an exact quadratic in the shape, each finger's information a
    third of its prior's (as measured on renders: H about 1e-5 a frame on the diagonal against
    prior_finger 3e-5), the pinky's none. Once the estimate has come near (its windows grew)
    the prior counts once a window: the seen fingers end within 2 % of the truth (measured
    0.934 for a true 0.923) and the unseen one stays at 1. Added to the window's mean, once a
    frame, it held them a quarter of the way from 1 (0.980 for 0.923)."""
    from tracker.config import ShapeConfig
    from tracker.model import FINGERS
    from tracker.shape import ShapeEstimator

    truth = np.array([1.0, 1.02, 0.923, 0.95, 1.057, 0.932, 1.0, 1.0])   # scale, thumb ... pinky, build
    H = np.diag([2e-4, 1e-5, 1e-5, 1e-5, 1e-5, 0.0, 0.0, 0.0])
    est, shape = ShapeEstimator(ShapeConfig()), HandShape()
    for _ in range(300):
        cur = np.array([shape.scale] + [dict(shape.finger_scale).get(f, 1.0) for f in FINGERS] +
                       [shape.finger_thickness, shape.palm_width])
        est.add(H, H @ (cur / truth - 1.0))        # its step -H^-1 g lands on the truth
        if est.due:
            shape = est.step(shape)
        if est.frozen:
            break
    assert est.frozen
    k = np.array([shape.scale] + [dict(shape.finger_scale)[f] for f in FINGERS])
    assert np.all(np.abs(k[:5] / truth[:5] - 1.0) < 0.02), k
    assert k[5] == pytest.approx(1.0, abs=1e-3)
    assert shape.finger_thickness == pytest.approx(1.0, abs=1e-3) and shape.palm_width == pytest.approx(1.0, abs=1e-3)


def test_the_build_is_estimated_only_when_asked_and_only_from_frames_that_show_it():
    """Frames whose energy is an exact quadratic in the shape, the build (thickness 0.88, palm
    width 1.08) well seen. With the build's estimate on, the estimate lands within 2 % of it;
    frames summed without it (a grasp's curled fingers) leave it where it is; by default (off)
    it stays at 1 and the size's estimate is what it was."""
    from dataclasses import replace as replace_

    from tracker.config import ShapeConfig
    from tracker.model import FINGERS
    from tracker.shape import ShapeEstimator

    truth = np.array([0.95, 1.0, 1.0, 1.0, 1.0, 1.0, 0.88, 1.08])
    H = np.diag([2e-4, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 3e-5, 3e-5])

    def run(config, build=True, frames=300):
        est, shape = ShapeEstimator(config), HandShape()
        for _ in range(frames):
            cur = np.array([shape.scale] + [dict(shape.finger_scale).get(f, 1.0) for f in FINGERS] +
                           [shape.finger_thickness, shape.palm_width])
            g = H @ (cur / truth - 1.0)
            est.add(*((H, g) if build else (H[:6, :6], g[:6])))
            if est.due:
                shape = est.step(shape)
            if est.frozen:
                break
        return shape

    on = replace_(ShapeConfig(), estimate_thickness=True, estimate_palm_width=True)
    shape = run(on)
    assert shape.finger_thickness == pytest.approx(0.88, rel=0.02) and shape.palm_width == pytest.approx(1.08, rel=0.02)
    assert shape.scale == pytest.approx(0.95, rel=0.02)
    held = run(on, build=False)
    assert held.finger_thickness == 1.0 and held.palm_width == 1.0 and held.scale == pytest.approx(0.95, rel=0.02)
    default = run(ShapeConfig())
    assert default.finger_thickness == 1.0 and default.palm_width == 1.0 and default.scale == held.scale


def test_finger_search_tries_the_last_frames_finger():
    """A finger the stages put wrong in abduction too (the ring turned 12 deg into the gap
    beside it, its PIP folded 50 deg) on an open hand: at that abduction the grid's flexions
    only explain it folded; the last frame's finger (abduction included), tried beside them,
    puts it back (within 3 deg of the truth on every angle; without it the ring ends at MCP 60
    and PIP 30 deg)."""
    truth = sequence_poses("single-finger")[0].copy()
    ref = PoseRefiner(HandModel())
    ch = ref.chains
    data = _frame(truth)
    start = truth.copy()
    free = ch.free_of(truth.angles)
    free[3, 1] -= np.radians(12)
    free[3, 2] = np.radians(50)
    start.angles = ch.angles_of(free, truth.angles)
    got = ch.free_of(ref.finger_search(start, data, last=truth).angles)
    assert np.degrees(np.abs(got - ch.free_of(truth.angles))).max() < 3.0
    got = ch.free_of(ref.finger_search(start, data).angles)
    assert np.degrees(got[3, [0, 2]]).max() > 20.0          # measured: MCP 60, PIP 30 deg


def test_finger_search_keeps_a_finger_near_its_detected_tip():
    """A detected tip the finger agrees with: the search takes no flexion that moves the
    model's tip farther than RefineConfig.search_tip_gate_m from it (in 3D: a finger folding
    toward the camera hardly moves in the image). Here the data have the ring and pinky folded
    and the start has them straight; a tip "detected" at the straight pinky's tip holds the
    pinky, while the ring, without one, is folded as before."""
    truth = sequence_poses("single-finger")[0].copy()
    ref = PoseRefiner(HandModel())
    ch = ref.chains
    free = ch.free_of(truth.angles)
    free[3:5, 0], free[3:5, 2] = np.radians(80), np.radians(90)
    truth.angles = ch.angles_of(free, truth.angles)
    data = _frame(truth)
    start = truth.copy()
    start.angles = ch.angles_of(np.zeros((5, 3)), truth.angles)
    tip = ref.model.forward(start).fingertips[4]
    searched = ref.finger_search(start, data, tips={"pinky": tip})
    got = ch.free_of(searched.angles)
    assert np.degrees(got[3, [0, 2]]).min() > 45.0
    assert np.linalg.norm(ref.model.forward(searched).fingertips[4] - tip) <= ref.cfg.search_tip_gate_m
    # without the tip the pinky is folded (test_finger_search_folds_a_folded_finger)
    assert np.degrees(ch.free_of(ref.finger_search(start, data).angles)[4, [0, 2]]).min() > 45.0
