"""Fingers through each other (tracker.collision) and the refinement's collision term."""

from __future__ import annotations

import numpy as np

from tracker.collision import closest_on_segments, finger_contacts
from tracker.fit import SkinDistance
from tracker.model import ANGLE_INDEX, HandModel, Pose
from tracker.refine import N_PARAMS, PoseRefiner
from tracker.synth import sequence_poses


def test_closest_points_of_segments_against_a_dense_search():
    rng = np.random.default_rng(0)
    a, u, b, v = (rng.normal(size=(300, 3)) for _ in range(4))
    v[:20] = 2.0 * u[:20]                                   # parallel pairs too
    s, t = closest_on_segments(a, u, b, v)
    assert ((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)).all()
    d = np.linalg.norm(a + s[:, None] * u - b - t[:, None] * v, axis=1)
    g = np.linspace(0.0, 1.0, 401)
    P = a[:, None] + g[None, :, None] * u[:, None]
    Q = b[:, None] + g[None, :, None] * v[:, None]
    dense = np.linalg.norm(P[:, :, None] - Q[:, None], axis=-1).reshape(len(a), -1).min(1)
    # never farther than the true minimum; the grid's own step bounds how much nearer
    assert (d <= dense + 1e-12).all() and (dense - d).max() < 1e-3


def _squeezed(model: HandModel, deg: float) -> Pose:
    """An open hand whose index and middle fingers are turned into each other by ``deg``."""
    pose = sequence_poses("abduction")[0].copy()
    kin = model.forward(pose)
    toward = kin.fingertips[2] - kin.fingertips[1]          # index tip -> middle tip
    best = None
    for sign in (1.0, -1.0):                                # the sign that closes the gap
        p = pose.copy()
        p.angles[ANGLE_INDEX["index_mcp_abd"]] = sign * np.radians(deg)
        moved = model.forward(p).fingertips[1] - kin.fingertips[1]
        if best is None or moved @ toward > best[0]:
            best = (moved @ toward, p)
    return best[1]


def test_true_poses_do_not_collide_and_squeezed_fingers_do():
    model = HandModel()
    skin = SkinDistance(model)
    for seq in ("grasp", "abduction", "two-finger"):
        for pose in sequence_poses(seq)[::10]:
            a, ab = skin.segments(model.forward(pose))
            assert len(finger_contacts(a, ab, skin.r0, skin.r1, 0.0).depth) == 0, seq
    a, ab = skin.segments(model.forward(_squeezed(model, 15.0)))
    c = finger_contacts(a, ab, skin.r0, skin.r1, 0.1)
    assert len(c.depth) > 0 and set(zip(c.i // 3, c.j // 3)) == {(1, 2)}
    assert c.depth.max() > 0.003 and np.allclose(np.linalg.norm(c.normal, axis=1), 1.0)
    assert (c.normal @ (c.x_i - c.x_j).T).diagonal().min() >= 0


def test_collision_rows_are_the_derivatives_of_the_overlap():
    model = HandModel()
    ref = PoseRefiner(model)
    pose = _squeezed(model, 15.0)
    kin = model.forward(pose)
    (b1, x1, a1, b2, x2, a2, r0), = ref._collisions(kin)
    W, V = ref.twists(pose, kin)
    J = ref._rows(W, V, b1, x1, a1) + ref._rows(W, V, b2, x2, a2)
    keep = r0 > 1e-4                     # contacts that a step of 1e-6 cannot end
    pairs = list(zip(b1, b2))
    for j in range(N_PARAMS):
        d = np.zeros(N_PARAMS)
        d[j] = 1e-6
        (c1, _, _, c2, _, _, r1), = ref._collisions(model.forward(ref._step(pose, d)))
        moved = dict(zip(zip(c1, c2), r1))
        fd = np.array([moved[p] for p in pairs]) - r0
        # the rows hold the nearest points' positions along the axes fixed, so the capsules'
        # taper (under 2 mm of radius over a phalanx) is left out: a few per cent at most
        scale = max(np.abs(J[keep, j]).max(), 1e-3)
        assert np.abs(fd / 1e-6 - J[:, j])[keep].max() < 0.05 * scale, f"parameter {j}"


def test_collision_steps_push_squeezed_fingers_apart():
    # Gauss-Newton on the collision term alone, with the refinement's trust region: the
    # fingers part within a few steps
    model = HandModel()
    ref = PoseRefiner(model)
    pose = _squeezed(model, 15.0)

    def overlap(p):
        blocks = ref._collisions(model.forward(p))
        return float(np.sum(blocks[0][-1] ** 2)) if blocks else 0.0

    before = overlap(pose)
    for _ in range(5):
        kin = model.forward(pose)
        blocks = ref._collisions(kin)
        if not blocks:
            break
        (b1, x1, a1, b2, x2, a2, r), = blocks
        W, V = ref.twists(pose, kin)
        J = ref._rows(W, V, b1, x1, a1) + ref._rows(W, V, b2, x2, a2)
        delta = -np.linalg.lstsq(J, r, rcond=None)[0]
        delta *= min(1.0, 1.0 / np.max(np.abs(delta) / ref._max_step))
        pose = ref._step(pose, delta)
    assert before > 1e-5 and overlap(pose) < 0.05 * before
