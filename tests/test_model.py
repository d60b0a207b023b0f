import numpy as np
import pytest

from tracker.model import (ANGLE_INDEX, ANGLE_NAMES, FINGER_ANGLE_NAMES, FINGERS, JOINT_NAMES, LABELS, HandModel,
                           HandShape, Pose, apply_coupling, euler_to_matrix, load_table,
                           matrix_to_euler)


def pose_with(**deg):
    p = Pose(palm_center=[0.0, 0.0, -0.5])
    for k, v in deg.items():
        p.angles[ANGLE_INDEX[k]] = np.radians(v)
    p.angles = apply_coupling(p.angles)
    return p


def test_dof_counts():
    t = load_table()
    # the paper's 27 DOF (6 global, 21 finger angles) and the two wrist angles beyond it
    assert len(FINGER_ANGLE_NAMES) == 21 and len(ANGLE_NAMES) == 23 and len(Pose().vector) == 29
    assert ANGLE_NAMES[21:] == ("wrist_flex", "wrist_dev")
    assert len(JOINT_NAMES) == 21 and JOINT_NAMES[0] == "wrist"   # wrist root + 20 joints
    assert len(t.free_angles) == 17                  # 3 free angles per finger, and the wrist
    assert np.all(t.lower_deg < t.upper_deg)


def test_zero_pose_conventions():
    m = HandModel()
    kin = m.forward(Pose(palm_center=[0.01, 0.02, -0.5]))
    j = dict(zip(JOINT_NAMES, kin.joints))
    v_t = j["middle_mcp"] - [0.01, 0.02, -0.5]
    assert np.allclose(v_t / np.linalg.norm(v_t), [0, 1, 0], atol=1e-9)   # palm -> middle MCP is +y
    assert j["thumb_tip"][0] > 0.04                                         # right thumb at +x
    assert all(j[f"{f}_tip"][1] > j[f"{f}_mcp"][1] for f in FINGERS[1:])    # fingers up
    # the palm faces the camera: the palm skin is in front (+z) of the palm centre
    palm = m.mesh(Pose(palm_center=[0, 0, -0.5]))
    assert palm.vertices[palm.vertex_attributes["label"] == LABELS["palm"]][:, 2].max() > -0.5 + 0.01


def test_euler_roundtrip_and_zyx():
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.uniform([-1.4, -1.4, -3], [1.4, 1.4, 3])
        assert np.allclose(matrix_to_euler(euler_to_matrix(*a)), a, atol=1e-9)
    rz = euler_to_matrix(0, 0, np.pi / 2)
    assert np.allclose(rz @ [0, 1, 0], [-1, 0, 0], atol=1e-12)
    assert np.allclose(euler_to_matrix(0.3, 0, 0) @ [0, 0, 1], [0, -np.sin(0.3), np.cos(0.3)])


def test_flexion_and_abduction_signs():
    m = HandModel()
    tip = lambda p, f: m.forward(p).joints[JOINT_NAMES.index(f"{f}_tip")]
    open_ = pose_with()
    for f in FINGERS[1:]:
        bent = pose_with(**{f"{f}_mcp_flex": 45})
        assert tip(bent, f)[2] > tip(open_, f)[2] + 0.02    # flexion curls toward the palm side
    assert tip(pose_with(index_mcp_abd=15), "index")[0] > tip(open_, "index")[0] + 0.01
    assert tip(pose_with(pinky_mcp_abd=-15), "pinky")[0] < tip(open_, "pinky")[0] - 0.01
    assert tip(pose_with(thumb_cmc_flex=40), "thumb")[0] < tip(open_, "thumb")[0] - 0.01


def test_coupling():
    a = apply_coupling(pose_with(index_pip_flex=60, thumb_mcp_flex=30).angles)
    assert np.isclose(np.degrees(a[ANGLE_INDEX["index_dip_flex"]]), 40.0, atol=0.01)
    assert np.degrees(a[ANGLE_INDEX["thumb_ip_flex"]]) > 0


def test_left_hand_mirrors_right():
    p = pose_with(index_mcp_flex=30, thumb_cmc_abd=20)
    p.rotation[:] = np.radians([5, -8, 30])
    right, left = HandModel(HandShape(hand="right")), HandModel(HandShape(hand="left"))
    R = euler_to_matrix(*p.rotation)
    to_hand = lambda X: (X - p.palm_center) @ R          # camera -> hand frame
    jr, jl = to_hand(right.forward(p).joints), to_hand(left.forward(p).joints)
    assert np.allclose(jl, jr * [-1, 1, 1], atol=1e-9)
    for b in left.forward(p).bones:
        assert np.isclose(np.linalg.det(b[:3, :3]), 1.0)   # still proper rotations
    ml = left.mesh(p)
    assert ml.is_winding_consistent and ml.volume > 0        # mirrored skin keeps outward normals


def test_scale_and_finger_lengths():
    p = Pose(palm_center=[0, 0, -0.5])
    base = HandModel().forward(p).joints - p.palm_center
    big = HandModel(HandShape(scale=1.2)).forward(p).joints - p.palm_center
    assert np.allclose(big, 1.2 * base)
    long_index = HandModel(HandShape(finger_scale=(("index", 1.3),))).forward(p).joints - p.palm_center
    i_tip, m_tip = JOINT_NAMES.index("index_tip"), JOINT_NAMES.index("middle_tip")
    assert np.allclose(long_index[m_tip], base[m_tip])
    assert np.linalg.norm(long_index[i_tip] - base[i_tip]) > 0.02


def test_finger_thickness_and_palm_width():
    """The build beyond the size: thickness scales every finger's radii (their skin's distance
    from the bone axis), not their lengths; palm width widens the palm across the hand and moves
    the fingers' bases with it, not along it; both round-trip through the track output's keys,
    and shapes saved before them read as 1."""
    p = Pose(palm_center=[0, 0, -0.5])
    base, thin = HandModel(), HandModel(HandShape(finger_thickness=0.8))
    assert np.allclose(thin.forward(p).joints, base.forward(p).joints)
    assert all(np.allclose(thin.radii[f], 0.8 * base.radii[f]) for f in FINGERS)
    lab = base.skin.label
    width = lambda m, part: np.ptp(m.posed_vertices(p)[lab == LABELS[part], 0])   # noqa: E731
    assert width(thin, "middle") / width(base, "middle") == pytest.approx(0.8, abs=0.02)
    wide = HandModel(HandShape(palm_width=1.1))
    assert width(wide, "palm") / width(base, "palm") == pytest.approx(1.1, abs=0.01)
    jw, jb = wide.forward(p).joints - p.palm_center, base.forward(p).joints - p.palm_center
    bases = jb[1::4, 0]                                     # each finger's first joint, across
    assert np.allclose(jw[:, 1:], jb[:, 1:]) and np.allclose(jw[1:, 0] - jb[1:, 0], np.repeat(0.1 * bases, 4))
    shape = HandShape(scale=0.9, finger_scale=(("ring", 1.05),), hand="left", finger_thickness=0.9,
                      palm_width=1.07)
    assert HandShape.from_json(shape.to_json(), hand="left") == shape
    assert HandShape.from_json({"scale": 0.9}).finger_thickness == 1.0
    with pytest.raises(ValueError, match="palm_width"):
        HandShape.from_json({"scale": 1.0, "palm_width": 0})
    with pytest.raises(ValueError, match="finger_thickness"):
        HandShape(finger_thickness=-1.0)


def test_skin_labels_and_size():
    m = HandModel()
    mesh = m.mesh(Pose(palm_center=[0, 0, -0.5]))
    labels = mesh.vertex_attributes["label"]
    assert set(np.unique(labels)) == set(range(1, 8))
    hand = mesh.vertices[labels != LABELS["forearm"]]
    assert 0.17 < np.ptp(hand[:, 1]) < 0.23                    # wrist to middle tip ~ 19 cm
    palm = mesh.vertices[labels == LABELS["palm"]]
    assert 0.022 < np.ptp(palm[:, 2]) < 0.035                  # a palm of realistic thickness
    # the model fingertip is the far end of the skin on the distal bone's axis
    kin = m.forward(Pose(palm_center=[0, 0, -0.5]))
    mid = mesh.vertices[labels == LABELS["middle"]]
    assert np.isclose(mid[:, 1].max(), kin.fingertips[2][1], atol=5e-4)


def test_each_piece_is_trimeshs_closed_outward_hull(monkeypatch):
    """The model's own hull is the mesh trimesh's convex hull and its repairs give (same
    vertices, faces, winding), closed and wound outward, for any size, side and finger length."""
    import trimesh

    import tracker.model as model_module

    def trimesh_hull(points):
        m = trimesh.convex.convex_hull(points)
        m.fix_normals()
        return m

    for shape in (HandShape(scale=0.8, hand="left"), HandShape(scale=1.2, finger_scale={"thumb": 0.93})):
        ours = HandModel(shape)
        monkeypatch.setattr(model_module, "_hull", trimesh_hull)
        theirs = HandModel(shape)
        monkeypatch.undo()
        for a, b in zip(ours.pieces, theirs.pieces):
            assert np.array_equal(a.mesh.vertices, b.mesh.vertices), a.name
            assert np.array_equal(a.mesh.faces, b.mesh.faces), a.name
            assert a.mesh.is_watertight and a.mesh.volume > 0, a.name


def test_fingers_taper_toward_tips():
    t = load_table().raw["fingers"]
    for f in FINGERS:
        assert np.all(np.diff(t[f]["radii"]) < 0), f


def test_pose_json_roundtrip_and_errors():
    p = pose_with(index_pip_flex=30)
    q = Pose.from_json(p.to_json())
    assert np.allclose(q.vector, p.vector)
    assert np.all(Pose.from_json({"palm_center": [0, 0, -0.4]}).angles == 0)   # missing angles are 0
    with pytest.raises(ValueError, match="unknown angle 'index_flex'"):
        Pose.from_json({"angles_deg": {"index_flex": 3}})
    with pytest.raises(ValueError, match="3 numbers"):
        Pose.from_json({"palm_center": [0, 0]})


@pytest.mark.parametrize("hand", ["right", "left"])
def test_finger_bases_are_the_chains_first_joints(hand):
    """finger_bases (the fingertip stage's finger-end test) gives the joints of forward that
    start each chain, whatever the finger angles: they move with the palm only."""
    m = HandModel(HandShape(hand=hand))
    rng = np.random.default_rng(0)
    for _ in range(5):
        p = Pose(rng.normal(0, 0.1, 3), rng.normal(0, 0.5, 3), rng.normal(0, 0.8, len(ANGLE_NAMES)))
        assert np.abs(m.forward(p).joints[1::4] - m.finger_bases(p)).max() < 1e-12
