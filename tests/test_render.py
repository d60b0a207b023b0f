import numpy as np
import pyrender
import pytest
import trimesh
from scipy.spatial import cKDTree

from tracker.camera import Intrinsics, backproject, depth_to_points, project
from tracker.model import ANGLE_INDEX, LABELS, HandModel, HandShape, Pose, apply_coupling
from tracker.render import Renderer, pyrender_camera


def bent_pose():
    p = Pose(palm_center=[0.01, -0.01, -0.52], rotation=np.radians([8, -10, 25]))
    for k, v in dict(index_mcp_flex=30, middle_pip_flex=50, ring_mcp_flex=60, ring_pip_flex=80,
                     pinky_mcp_abd=-15, thumb_cmc_abd=30, thumb_mcp_flex=20).items():
        p.angles[ANGLE_INDEX[k]] = np.radians(v)
    p.angles = apply_coupling(p.angles)
    return p


def test_outputs_shapes_and_consistency(renderer, K):
    r = renderer.render(bent_pose())
    assert r.depth_mm.shape == (240, 320) and r.depth_mm.dtype == np.float32
    assert r.labels.shape == (240, 320) and r.labels.dtype == np.uint8
    assert np.array_equal(r.labels > 0, r.depth_mm > 0)     # no wall: hand pixels = readings
    assert set(np.unique(r.labels)) == set(range(8))
    hand = r.depth_mm[r.labels > 0]
    assert 380 < hand.min() < hand.max() < 700
    assert len(r.points) == (r.labels > 0).sum()
    v, u = r.pixels.T
    assert np.allclose(project(r.points, K), np.stack([u, v], 1), atol=1e-6)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_depth_roundtrip_on_mesh_surface(K, hand):
    """Back-projected palm and finger pixels land on the posed mesh (median < 2 mm)."""
    model = HandModel(HandShape(hand=hand))
    pose = bent_pose()
    with Renderer(K, model) as rr:
        r = rr.render(pose)
    mesh = model.mesh(pose)
    samples, face = trimesh.sample.sample_surface(mesh, 400_000, seed=0)
    sample_label = mesh.vertex_attributes["label"][mesh.faces[face, 0]]
    hand_px = (r.labels >= LABELS["palm"]) & (r.labels <= LABELS["pinky"])
    pts, pix = depth_to_points(r.depth_mm, K, mask=hand_px)
    dist, idx = cKDTree(samples).query(pts)
    assert np.median(dist) < 2e-3, np.median(dist)
    assert np.percentile(dist, 95) < 4e-3
    # each pixel's label is the part of the surface it sees
    assert np.mean(sample_label[idx] == r.labels[pix[:, 0], pix[:, 1]]) > 0.97
    if hand == "left":   # the left thumb is on the other side of the palm in the image
        thumb_u = pix[r.labels[pix[:, 0], pix[:, 1]] == LABELS["thumb"], 1].mean()
        pinky_u = pix[r.labels[pix[:, 0], pix[:, 1]] == LABELS["pinky"], 1].mean()
        R = np.cos(pose.rotation[2])
        assert (thumb_u < pinky_u) if R > 0 else (thumb_u > pinky_u)


def test_pixel_centre_convention(K):
    """A small sphere at a known point is drawn centred on project(point), within 0.1 px."""
    p = np.array([0.031, -0.017, -0.6])
    scene = pyrender.Scene(bg_color=[0, 0, 0, 0])
    scene.add(pyrender_camera(K))
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    T = np.eye(4)
    T[:3, 3] = p
    scene.add(pyrender.Mesh.from_trimesh(ball), pose=T)
    with Renderer(K) as r:    # make sure the module's platform set-up ran
        gl = r._gl
        depth = gl.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
    v, u = np.nonzero(depth > 0)
    assert np.allclose([u.mean(), v.mean()], project(p, K), atol=0.1)
    # and the depth is along the optical axis: the nearest point of the ball is at 0.58 m
    assert np.isclose(depth[depth > 0].min(), 0.58, atol=5e-4)


def test_background_wall(K):
    with Renderer(K, background_mm=2000.0) as rr:
        r = rr.render(bent_pose())
    bg = r.labels == 0
    assert np.allclose(r.depth_mm[bg], 2000.0, atol=1.0)
    assert np.all(r.depth_mm[~bg] < 1000.0)
    assert len(r.points) == (~bg).sum()            # the point cloud holds the hand only


def test_reuse_across_frames_and_resolutions(renderer):
    a = renderer.render(Pose(palm_center=[0, 0, -0.5]))
    b = renderer.render(Pose(palm_center=[0.05, 0, -0.5]))
    c = renderer.render(Pose(palm_center=[0, 0, -0.5]))
    assert np.array_equal(a.labels, c.labels) and not np.array_equal(a.labels, b.labels)
    K640 = Intrinsics.kinect_qvga().scaled(640, 480)
    with Renderer(K640) as big:
        d = big.render(Pose(palm_center=[0, 0, -0.5]))
    assert d.labels.shape == (480, 640)
    assert 3.5 < (d.labels > 0).sum() / (a.labels > 0).sum() < 4.5


def test_backproject_matches_design_formula(K):
    x = backproject(np.array([200.0]), np.array([50.0]), np.array([0.7]), K)[0]
    assert np.allclose(x, [(200 - K.cx) * 0.7 / K.fx, -(50 - K.cy) * 0.7 / K.fy, -0.7])


def test_dropped_renderer_does_not_break_others(K):
    """A renderer garbage-collected without close() leaves the other renderers working."""
    import gc

    keep = Renderer(K)
    r = Renderer(K)
    r = Renderer(K)          # the first second one is dropped here
    gc.collect()
    assert (keep.render(Pose(palm_center=[0, 0, -0.5])).labels > 0).any()
    assert (r.render(Pose(palm_center=[0, 0, -0.5])).labels > 0).any()
    keep.close()
    r.close()
