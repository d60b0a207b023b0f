"""The compiled loops (tracker.kernels) against the numpy forms they replace, written out here
as references, on a posed model and a rendered noisy frame: same values to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.camera import Intrinsics, project
from tracker.fit import region_points
from tracker.kernels import capsule_group_distance, jacobian_rows
from tracker.model import ANGLE_INDEX, N_BONES, HandModel, HandShape
from tracker.refine import FrameData, PoseRefiner
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, KinectNoise, sequence_poses

K = Intrinsics.kinect_qvga()


@pytest.fixture(scope="module", params=["right", "left"])
def posed(request):
    """A refiner of a hand 10 % larger, a grasp pose with a bent wrist, its kinematics, and the
    frame of a pose a little off it (so that some skin lies off the hand, some in front)."""
    model = HandModel(HandShape(hand=request.param, scale=1.1))
    pose = sequence_poses("grasp")[60].copy()
    pose.angles[ANGLE_INDEX["wrist_flex"]], pose.angles[ANGLE_INDEX["wrist_dev"]] = 0.3, -0.2
    with Renderer(K, model) as r:
        depth = r.render(pose, with_points=False).depth_mm
    depth = KinectNoise().apply(depth, np.random.default_rng(0))
    hand = region_points(depth, (depth > 0) & (depth < BACKGROUND_MM - 100), K, pose.palm_center, 0.2)
    frame = FrameData.build(hand, K, 400, slack_px=1)
    moved = pose.copy()
    moved.palm_center = pose.palm_center + [0.006, -0.004, 0.01]
    moved.angles = pose.angles + np.random.default_rng(1).normal(0, 0.1, pose.angles.shape)
    ref = PoseRefiner(model)
    return ref, moved, ref.model.forward(moved), frame


def test_nearest_skin_is_the_nearest_of_capsules_and_grids(posed):
    ref, _, kin, frame = posed
    p = np.vstack([frame.points, frame.points[:50] + [0.0, 0.0, 0.5]])   # some beyond the grids
    skin = ref.skin
    sd, t = skin.finger_distance(p, kin)                              # the numpy forms
    rd, rn = skin.rigid_distance(p, kin)
    n = np.arange(len(p))
    k, r = np.argmin(np.abs(sd), 1), np.argmin(np.abs(rd), 0)
    rigid = np.abs(rd[r, n]) < np.abs(sd[n, k])
    a, ab = skin.segments(kin)
    normal = p - (a[k] + t[n, k, None] * ab[k])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal[rigid] = rn[r[rigid], n[rigid]]
    want_bone = np.where(rigid, np.array([pc.bone for pc in skin.rigid])[r], 1 + k)
    resid, nrm, bone = skin.nearest(p, kin)
    assert rigid.sum() > 50 and (~rigid).sum() > 50                  # both kinds are exercised
    # the numpy capsule distance expands |p - a|^2, which loses about 1e-9 m: where two
    # pieces are that near alike (where phalanges meet, at their shared sphere) either may win
    want = np.where(rigid, rd[r, n], sd[n, k])
    other = bone != want_bone
    assert other.mean() < 0.1
    by_bone = np.full((len(p), N_BONES), np.inf)
    by_bone[:, 1:16] = sd
    for row, pc in enumerate(skin.rigid):
        by_bone[:, pc.bone] = rd[row]
    assert np.abs(np.abs(by_bone[n, bone]) - np.abs(want)).max() < 1e-8
    assert np.abs(resid - by_bone[n, bone]).max() < 1e-8
    assert np.abs(nrm - normal)[~other].max() < 1e-6


def _silhouette_numpy(ref: PoseRefiner, kin, frame: FrameData):
    """The silhouette and free-space rows as PoseRefiner._blocks computed them in numpy."""
    cfg = ref.cfg
    S, Sb = ref._samples
    x = np.einsum("nij,nj->ni", kin.bones[Sb, :3, :3], S) + kin.bones[Sb, :3, 3]
    uv = project(x, K)
    ui = np.clip(np.rint(uv[:, 0]).astype(int), 0, K.width - 1)
    vi = np.clip(np.rint(uv[:, 1]).astype(int), 0, K.height - 1)
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < K.width - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < K.height - 0.5)
    off = ~(inside & frame.mask[vi, ui])
    d = -x[:, 2]
    tgt = frame.nearest(ui[off], vi[off]).astype(float)
    s_uv = (uv[off] - tgt) * d[off, None] / np.array([K.fx, K.fy])
    xo, bo = x[off], Sb[off]
    ws = np.sqrt(cfg.silhouette_weight / len(x))
    one, zero = np.full(len(xo), ws), np.zeros(len(xo))
    blocks = [(bo, xo, np.stack([one, zero, ws * xo[:, 0] / d[off]], 1), s_uv[:, 0] * ws),
              (bo, xo, np.stack([zero, -one, -ws * xo[:, 1] / d[off]], 1), s_uv[:, 1] * ws)]
    d_obs = frame.depth_mm[vi, ui].astype(float) * 1e-3
    front = ~off & (d_obs > 0) & (d_obs > d + cfg.free_space_margin_m)
    wz = np.sqrt(cfg.free_space_weight / len(x))
    up = np.zeros((int(front.sum()), 3))
    up[:, 2] = wz
    blocks.append((Sb[front], x[front], up, (d_obs[front] - cfg.free_space_margin_m - d[front]) * wz))
    return tuple(np.concatenate(part) for part in zip(*blocks)), int(off.sum()), int(front.sum())


def test_silhouette_rows_are_the_numpy_rows(posed):
    ref, pose, kin, frame = posed
    rows, n_off, n_front = _silhouette_numpy(ref, kin, frame)
    assert n_off > 20 and n_front > 20
    blocks, (_, off_share, _) = ref._blocks(pose, kin, frame, None)
    got = blocks[1]                                                   # after the data rows
    assert off_share == pytest.approx((n_off + n_front) / len(ref._samples[0]))
    assert np.array_equal(got[0], rows[0])
    for g, w in zip(got[1:], rows[1:]):
        assert g.shape == w.shape and np.abs(g - w).max() < 1e-12


def test_twists_and_jacobian_rows_are_the_numpy_ones(posed):
    ref, pose, kin, frame = posed
    W, V = ref.twists(pose, kin)
    # the numpy form: a scatter-add of each joint row's twist over the bones it turns
    W2, V2 = np.zeros_like(W), np.zeros_like(V)
    W2[:, 3:6], V2[:, 0:3] = np.eye(3), np.eye(3)
    V2[:, 3:6] = -np.cross(np.eye(3), pose.palm_center)
    moved = W.copy()
    moved[:, :6] = 0.0
    assert np.abs(moved).max() > 0.1                                  # the joints' twists are there
    b, x, a, _ = ref._stack(ref._blocks(pose, kin, frame, None)[0])
    c = np.hstack([np.cross(x, a), a])
    want = np.einsum("nk,njk->nj", c, np.concatenate([W, V], 2)[b])
    assert np.abs(jacobian_rows(W, V, b, x, a) - want).max() < 1e-12
    assert np.abs(W[:, :6] - W2[:, :6]).max() == 0 and np.abs(V[:, :6] - V2[:, :6]).max() < 1e-15


def test_chain_transforms_are_the_chains_matrix_products():
    model = HandModel(HandShape(hand="right", scale=0.9))
    angles = np.random.default_rng(2).uniform(-0.8, 0.8, len(model.table.lower_deg))
    bones, joints = model.local_transforms(angles)
    flex = angles[model._flex_idx]
    abd = np.where(model._has_abd, -angles[model._abd_idx], 0.0)
    R, p = model._base_R, model._base_p
    for k in range(3):                                                # the chains, numpy
        c, s, cz, sz = np.cos(flex[:, k]), np.sin(flex[:, k]), np.cos(abd[:, k]), np.sin(abd[:, k])
        Rj = np.stack([np.stack([cz, -sz * c, sz * s], -1), np.stack([sz, cz * c, -cz * s], -1),
                       np.stack([np.zeros(5), s, c], -1)], -2)
        assert np.abs(joints[1 + 4 * np.arange(5) + k] - p).max() < 1e-15
        R = R @ Rj
        assert np.abs(bones[1 + 3 * np.arange(5) + k, :3, :3] - R).max() < 1e-15
        p = p + R[:, :, 1] * model._lengths[:, k, None]
    assert np.abs(joints[1 + 4 * np.arange(5) + 3] - p).max() < 1e-15


def test_group_and_grid_distances_are_the_numpy_ones(posed):
    ref, _, kin, frame = posed
    skin, p = ref.skin, frame.points
    a, ab = skin.segments(kin)
    got = capsule_group_distance(p, a, ab, skin.seg_len ** 2, skin.r0, skin.r1 - skin.r0, 3)
    want = np.abs(skin.finger_distance(p, kin)[0]).reshape(len(p), 5, 3).min(2)
    assert got.shape == (len(p), 5) and np.abs(got - want).max() < 1e-8
    far = np.vstack([p, p[:20] + [0.0, 0.0, 0.5]])                   # beyond the grids: inf
    got, want = skin.rigid_only_distance(far, kin), skin.rigid_distance(far, kin)[0]
    assert np.isinf(got[:, -20:]).all() and np.array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    assert fin.sum() > 100 and np.abs(got[fin] - want[fin]).max() < 1e-12


_LOADED_AT_START = r"""
import numpy as np
import tracker.kernels as kn
from tracker.camera import Intrinsics
from tracker.model import HandModel, HandShape
from tracker.pipeline import Tracker
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, sequence_poses

K = Intrinsics.kinect_qvga()
poses = sequence_poses("grasp")[:4]
with Renderer(K, HandModel(HandShape(hand="{hand}", scale=0.9)), background_mm=BACKGROUND_MM) as r:
    depths = [r.render(p, with_points=False).depth_mm for p in poses]
loaded = lambda: {{n: len(f.signatures) for n, f in vars(kn).items() if hasattr(f, "signatures")}}
with Tracker(K, hand="{hand}") as tr:
    made = loaded()
    states = [tr.update(d, i / 30) for i, d in enumerate(depths)]
assert all(s.hand_found for s in states)
print(made == loaded(), sum(made.values()), made, loaded())
"""


@pytest.mark.parametrize("hand", ["right", "left"])
def test_a_tracker_loads_every_kernel_when_made_not_on_its_frames(hand):
    """Made in a fresh process, the tracker has run each compiled loop with every array type
    its frames (a start, tracked frames, the shape's estimate) call it with."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    res = subprocess.run([sys.executable, "-c", _LOADED_AT_START.format(hand=hand)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    same, n, *_ = res.stdout.split(" ", 2)
    assert same == "True" and int(n) >= 8, res.stdout
