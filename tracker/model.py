"""The 27-DOF hand model of the paper's section 4: skeleton, constraints, kinematics, skin.

The skeleton is a tree rooted at the wrist with 20 joints below it (15 articulations and the 5
fingertips); its pose has 6 global DOF (palm centre and ZYX Euler angles, docs/conventions.md) and 21 local
angles, reduced to 15 free ones by the dynamic coupling of the assets table. Beyond the paper,
two wrist angles (``wrist_flex``, ``wrist_dev``) turn the forearm about the wrist joint, so a
bent wrist no longer turns the palm; the global rotation stays the palm's. The skin is a set of
rigid, smooth pieces, one per bone (palm, 15 phalanges, forearm), each carrying its part label,
so posing the mesh is one rigid transform per bone.

Everything a user may tune (bone lengths, radii, limits, coupling) is in ``assets/hand_model.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from .kernels import chain_transforms

TABLE_PATH = Path(__file__).resolve().parents[1] / "assets" / "hand_model.json"

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
LABELS = {"background": 0, "palm": 1, "thumb": 2, "index": 3, "middle": 4, "ring": 5,
          "pinky": 6, "forearm": 7}
FINGER_LABEL = {f: LABELS[f] for f in FINGERS}
_JOINTS_OF = {"thumb": ("cmc", "mcp", "ip", "tip")}
_JOINTS_OF.update({f: ("mcp", "pip", "dip", "tip") for f in FINGERS[1:]})
#: wrist root + 20 joints (4 per finger, the last one the fingertip)
JOINT_NAMES = ("wrist",) + tuple(f"{f}_{j}" for f in FINGERS for j in _JOINTS_OF[f])
#: bone 0 is the palm; bones 1 + 3 i .. 3 + 3 i are the three segments of FINGERS[i]; the
#: last is the forearm, turned about the wrist joint by the wrist angles
FOREARM_BONE = 1 + 3 * len(FINGERS)
N_BONES = FOREARM_BONE + 1
_MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])
_TIP_JOINTS = [JOINT_NAMES.index(f"{f}_tip") for f in FINGERS]   # Kinematics.fingertips


@dataclass(frozen=True)
class HandTable:
    """The assets table, parsed: everything about the hand that is data, not code."""

    raw: dict
    angle_names: tuple[str, ...]
    lower_deg: np.ndarray
    upper_deg: np.ndarray
    coupling: tuple[tuple[int, int, float], ...]  # (derived index, source index, ratio)
    global_limits_deg: np.ndarray  # (3, 2) rows rx, ry, rz

    @property
    def free_angles(self) -> tuple[str, ...]:
        derived = {d for d, _, _ in self.coupling}
        return tuple(n for i, n in enumerate(self.angle_names) if i not in derived)


@lru_cache(maxsize=4)
def load_table(path: str | Path = TABLE_PATH) -> HandTable:
    """Read the hand-model table (``assets/hand_model.json``)."""
    raw = json.loads(Path(path).read_text())
    names = tuple(a[0] for a in raw["angles"])
    index = {n: i for i, n in enumerate(names)}
    g = raw["global_rotation_limits_deg"]
    return HandTable(
        raw=raw,
        angle_names=names,
        lower_deg=np.array([a[1] for a in raw["angles"]], dtype=float),
        upper_deg=np.array([a[2] for a in raw["angles"]], dtype=float),
        coupling=tuple((index[d], index[s], float(r)) for d, s, r in raw["coupling"]),
        global_limits_deg=np.array([g["rx"], g["ry"], g["rz"]], dtype=float),
    )


ANGLE_NAMES = load_table().angle_names
ANGLE_INDEX = {n: i for i, n in enumerate(ANGLE_NAMES)}
#: the wrist's two angles (beyond the paper), and the paper's 21 finger angles over which the
#: local pose error is measured
WRIST_ANGLES = ("wrist_flex", "wrist_dev")
FINGER_ANGLE_NAMES = tuple(n for n in ANGLE_NAMES if n not in WRIST_ANGLES)
FINGER_ANGLE_INDEX = np.array([ANGLE_INDEX[n] for n in FINGER_ANGLE_NAMES])


def finger_angle_slots(finger: str) -> tuple[tuple[int, int | None], ...]:
    """(flexion index, abduction index or None) of the three joints of ``finger``."""
    if finger == "thumb":
        names = (("thumb_cmc_flex", "thumb_cmc_abd"), ("thumb_mcp_flex", "thumb_mcp_abd"),
                 ("thumb_ip_flex", None))
    else:
        names = ((f"{finger}_mcp_flex", f"{finger}_mcp_abd"), (f"{finger}_pip_flex", None),
                 (f"{finger}_dip_flex", None))
    return tuple((ANGLE_INDEX[f], ANGLE_INDEX[a] if a else None) for f, a in names)


# --------------------------------------------------------------------------- rotations

def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def euler_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz(rz) Ry(ry) Rx(rx), the paper's ZYX convention (radians)."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    return np.array([
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ])


def matrix_to_euler(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix`: (rx, ry, rz) in radians, ry in [-pi/2, pi/2]."""
    ry = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    rx = np.arctan2(R[2, 1], R[2, 2])
    rz = np.arctan2(R[1, 0], R[0, 0])
    return np.array([rx, ry, rz])


def rotation_angle(R: np.ndarray) -> float:
    """The angle (radians, 0 to pi) of the rotation matrix ``R``."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def _frame(y: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns are (x, y, z) with y along ``y`` and z as close to ``z_hint``."""
    y = np.asarray(y, float) / np.linalg.norm(y)
    z = np.asarray(z_hint, float) - np.dot(z_hint, y) * y
    z /= np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


def _rigid(R: np.ndarray | None = None, t=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


# --------------------------------------------------------------------------- pose and shape

@dataclass
class Pose:
    """A hand pose: palm centre (m), global ZYX rotation (rad) and the local angles (rad): the 21
    finger angles and the 2 wrist angles, ``ANGLE_NAMES`` order."""

    palm_center: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -0.55]))
    rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angles: np.ndarray = field(default_factory=lambda: np.zeros(len(ANGLE_NAMES)))

    def __post_init__(self):
        self.palm_center = np.asarray(self.palm_center, dtype=float).reshape(3)
        self.rotation = np.asarray(self.rotation, dtype=float).reshape(3)
        self.angles = np.asarray(self.angles, dtype=float).reshape(len(ANGLE_NAMES))

    def copy(self) -> "Pose":
        return Pose(self.palm_center.copy(), self.rotation.copy(), self.angles.copy())

    @property
    def vector(self) -> np.ndarray:
        """The pose numbers: tx, ty, tz (m), rx, ry, rz (rad), the local angles (rad)."""
        return np.concatenate([self.palm_center, self.rotation, self.angles])

    def angles_deg(self) -> dict[str, float]:
        return {n: float(np.degrees(a)) for n, a in zip(ANGLE_NAMES, self.angles)}

    def to_json(self) -> dict:
        """The docs/conventions.md pose keys (degrees in JSON)."""
        return {"palm_center": [float(x) for x in self.palm_center],
                "global_rotation_deg": [float(x) for x in np.degrees(self.rotation)],
                "angles_deg": self.angles_deg()}

    @classmethod
    def from_json(cls, obj: dict) -> "Pose":
        """Parse the docs/conventions.md pose keys; missing angles mean 0. Raises ValueError on bad keys."""
        try:
            center = np.asarray(obj.get("palm_center", [0.0, 0.0, -0.55]), dtype=float)
            rot = np.asarray(obj.get("global_rotation_deg", [0.0, 0.0, 0.0]), dtype=float)
        except (TypeError, ValueError) as e:
            raise ValueError(f"palm_center and global_rotation_deg must be numbers ({e})") from None
        if center.shape != (3,) or rot.shape != (3,):
            raise ValueError("palm_center and global_rotation_deg must each hold 3 numbers")
        angles = np.zeros(len(ANGLE_NAMES))
        given = obj.get("angles_deg", {}) or {}
        if not isinstance(given, dict):
            raise ValueError("angles_deg must be an object of angle name -> degrees")
        for name, value in given.items():
            if name not in ANGLE_INDEX:
                raise ValueError(f"unknown angle {name!r} (known: {', '.join(ANGLE_NAMES)})")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"angle {name!r} must be a number, got {value!r}")
            angles[ANGLE_INDEX[name]] = np.radians(value)
        return cls(center, np.radians(rot), angles)


def apply_coupling(angles: np.ndarray, table: HandTable | None = None) -> np.ndarray:
    """Set the derived angles from their sources (DIP = 2/3 PIP, thumb couplings)."""
    table = table or load_table()
    out = np.array(angles, dtype=float, copy=True)
    for d, s, r in table.coupling:
        out[..., d] = r * out[..., s]
    return out


def clip_to_limits(angles: np.ndarray, table: HandTable | None = None) -> np.ndarray:
    """Clip local angles (rad) to the static limits of the table."""
    table = table or load_table()
    return np.clip(angles, np.radians(table.lower_deg), np.radians(table.upper_deg))


def limit_violations(pose: Pose, table: HandTable | None = None, tol_deg: float = 1e-6) -> list[str]:
    """Human-readable list of the angles of ``pose`` outside the static limits."""
    table = table or load_table()
    deg = np.degrees(pose.angles)
    bad = (deg < table.lower_deg - tol_deg) | (deg > table.upper_deg + tol_deg)
    return [f"{table.angle_names[i]} = {deg[i]:.1f} outside [{table.lower_deg[i]:g}, "
            f"{table.upper_deg[i]:g}]" for i in np.flatnonzero(bad)]


@dataclass(frozen=True)
class HandShape:
    """Size, build and side of a hand: overall ``scale``, per-finger length factors,
    ``"right"|"left"``, and the build beyond the size: every finger's radii times
    ``finger_thickness``, the palm ``palm_width`` times as wide (across the hand; the fingers'
    bases move with it). Both are relative to the scaled model's (1: its proportions)."""

    scale: float = 1.0
    finger_scale: tuple[tuple[str, float], ...] = ()
    hand: str = "right"
    finger_thickness: float = 1.0
    palm_width: float = 1.0

    def __post_init__(self):
        if self.hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {self.hand!r}")
        for name in ("scale", "finger_thickness", "palm_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def length_factor(self, finger: str) -> float:
        return self.scale * dict(self.finger_scale).get(finger, 1.0)

    def to_json(self) -> dict:
        """The docs/conventions.md hand-shape keys: ``{"scale": s, "finger_scale": {finger: k},
        "finger_thickness": t, "palm_width": w}``."""
        k = dict(self.finger_scale)
        return {"scale": float(self.scale), "finger_scale": {f: float(k.get(f, 1.0)) for f in FINGERS},
                "finger_thickness": float(self.finger_thickness), "palm_width": float(self.palm_width)}

    @classmethod
    def from_json(cls, obj: dict | None, hand: str = "right") -> "HandShape":
        """Parse the hand-shape keys (None: the model's hand); ValueError names a bad key."""
        if obj is None:
            return cls(hand=hand)
        if not isinstance(obj, dict):
            raise ValueError(f"hand_shape must be an object, got {obj!r}")
        scale = obj.get("scale", 1.0)
        fs = obj.get("finger_scale", {}) or {}
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
            raise ValueError(f"hand_shape: scale must be a positive number, got {scale!r}")
        if not isinstance(fs, dict):
            raise ValueError("hand_shape: finger_scale must be an object of finger -> factor")
        for f, k in fs.items():
            if f not in FINGERS:
                raise ValueError(f"hand_shape: unknown finger {f!r} (known: {', '.join(FINGERS)})")
            if isinstance(k, bool) or not isinstance(k, (int, float)) or not k > 0:
                raise ValueError(f"hand_shape: finger_scale of {f} must be a positive number, got {k!r}")
        build = {}
        for key in ("finger_thickness", "palm_width"):       # (absent in shapes saved before them)
            v = obj.get(key, 1.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"hand_shape: {key} must be a positive number, got {v!r}")
            build[key] = float(v)
        return cls(scale=float(scale), hand=hand,
                   finger_scale=tuple((f, float(fs[f])) for f in FINGERS if f in fs and fs[f] != 1.0),
                   **build)


@dataclass
class Kinematics:
    """Forward-kinematics result in the camera frame."""

    joints: np.ndarray      # (21, 3), JOINT_NAMES order
    bones: np.ndarray       # (N_BONES, 4, 4) bone-to-camera transforms (proper rotations)

    @property
    def fingertips(self) -> np.ndarray:
        """(5, 3) model fingertips, FINGERS order."""
        return self.joints[_TIP_JOINTS]


@dataclass
class Piece:
    """One rigid, closed part of the skin, in its bone's frame."""

    name: str
    label: int
    bone: int
    mesh: trimesh.Trimesh


# --------------------------------------------------------------------------- the model

@lru_cache(maxsize=4)
def _unit_sphere(subdivisions: int) -> np.ndarray:
    """The unit icosphere's vertices (read-only: shared by every model built)."""
    v = np.array(trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0).vertices)
    v.flags.writeable = False
    return v


def _ellipsoid_points(center, radii, subdivisions: int = 2) -> np.ndarray:
    return np.asarray(center, float) + _unit_sphere(subdivisions) * np.asarray(radii, float)


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    """The convex hull of ``points``, wound outward: the mesh ``trimesh.convex.convex_hull``
    gives (same qhull options, vertices in the same order), each face turned by qhull's own
    outward plane instead of trimesh's repairs, which cost 3 times the hull itself (a hand's
    17 pieces are rebuilt at each step of its shape's estimate, while it is tracked)."""
    points = np.asarray(points, float)
    try:
        hull = ConvexHull(points, qhull_options="QbB Pp Qt")
    except QhullError:                    # a degenerate set: trimesh's own way, joggled
        return trimesh.convex.convex_hull(points)
    used = np.sort(hull.vertices)
    index = np.zeros(len(points), np.int64)
    index[used] = np.arange(len(used))
    faces, verts = index[hull.simplices], points[used]
    cross = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    keep = np.linalg.norm(cross, axis=1) > 0                  # qhull's zero-area faces
    faces, cross, planes = faces[keep], cross[keep], hull.equations[keep]
    inward = (cross * planes[:, :3]).sum(1) < 0
    faces[inward] = faces[inward][:, ::-1]
    return trimesh.Trimesh(verts, faces, process=False)


def _across(shape: HandShape) -> np.ndarray:
    """The hand frame's scaling of the palm's width (x: across the hand)."""
    return np.array([shape.palm_width, 1.0, 1.0])


def tapered_capsule(length: float, r0: float, r1: float, subdivisions: int = 2) -> trimesh.Trimesh:
    """Smooth capsule along +y from the origin whose far end reaches y = ``length``.

    The hull of a sphere of radius r0 at the origin and one of radius r1 touching y = length,
    so the finger narrows toward its tip and consecutive pieces meet in a shared sphere.
    """
    far = max(length - r1, 1e-4)
    pts = np.vstack([_ellipsoid_points([0, 0, 0], [r0] * 3, subdivisions),
                     _ellipsoid_points([0, far, 0], [r1] * 3, subdivisions)])
    return _hull(pts)


class HandModel:
    """Skeleton, forward kinematics and skin of one hand (size and side from ``shape``)."""

    def __init__(self, shape: HandShape = HandShape(), table: HandTable | None = None):
        self.shape = shape
        self.table = table or load_table()
        raw = self.table.raw
        s = shape.scale
        across = _across(shape)
        self.wrist = np.asarray(raw["wrist"], float) * s
        self.base = {}      # finger -> (base position, base rotation) in the hand frame
        self.lengths = {}   # finger -> 3 segment lengths
        self.radii = {}     # finger -> 4 radii (joints and tip)
        for f in FINGERS:
            g = raw["fingers"][f]
            curl = g.get("curl", [0.0, 0.0, 1.0])
            self.base[f] = (np.asarray(g["base"], float) * s * across, _frame(g["direction"], curl))
            self.lengths[f] = np.asarray(g["lengths"], float) * shape.length_factor(f)
            self.radii[f] = np.asarray(g["radii"], float) * s * shape.finger_thickness
        self.slots = {f: finger_angle_slots(f) for f in FINGERS}
        self._wrist_idx = [ANGLE_INDEX[n] for n in WRIST_ANGLES]
        # the chains as arrays (FINGERS order) for local_transforms
        self._base_R = np.array([self.base[f][1] for f in FINGERS])
        self._base_p = np.array([self.base[f][0] for f in FINGERS])
        self._lengths = np.array([self.lengths[f] for f in FINGERS])
        self._flex_idx = np.array([[fi for fi, _ in self.slots[f]] for f in FINGERS])
        self._has_abd = np.array([[ai is not None for _, ai in self.slots[f]] for f in FINGERS])
        self._abd_idx = np.array([[ai or 0 for _, ai in self.slots[f]] for f in FINGERS])
        self.pieces = self._build_pieces()
        self._recent: list[tuple[bytes, Kinematics]] = []     # forward()'s last few results

    @property
    def mirrored(self) -> bool:
        return self.shape.hand == "left"

    # ---- kinematics
    def local_transforms(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bone-to-hand transforms (N_BONES, 4, 4) and joints (21, 3) of a right hand.

        The five chains at once: joint k of a finger turns by Rz(-abduction) Rx(flexion)
        (flexion curls toward +z, the palm; abduction toward +x, the thumb side), then its
        bone runs along its own +y. The hand sits on the forearm the same way, by
        Rz(-wrist_dev) Rx(wrist_flex) about the wrist joint, so the forearm's transform in the
        hand frame is the inverse of that turn (the identity at zero wrist angles).
        """
        a = np.asarray(angles, float)
        flex, abd = a[self._flex_idx], np.where(self._has_abd, -a[self._abd_idx], 0.0)   # (5, 3)
        bones = np.zeros((N_BONES, 4, 4))
        bones[:, 3, 3] = 1.0
        bones[0] = np.eye(4)
        joints = np.empty((len(JOINT_NAMES), 3))
        joints[0] = self.wrist
        chain_transforms(self._base_R, self._base_p, self._lengths, flex, abd, bones, joints)
        f, dv = a[self._wrist_idx]
        cf, sf, cd, sd = np.cos(f), np.sin(f), np.cos(dv), np.sin(dv)
        # (Rz(-dev) Rx(flex))^T = Rx(-flex) Rz(dev)
        Rw = np.array([[cd, -sd, 0.0], [cf * sd, cf * cd, sf], [-sf * sd, -sf * cd, cf]])
        bones[FOREARM_BONE, :3, :3] = Rw
        bones[FOREARM_BONE, :3, 3] = self.wrist - Rw @ self.wrist
        return bones, joints

    def global_transform(self, pose: Pose) -> np.ndarray:
        return _rigid(euler_to_matrix(*pose.rotation), pose.palm_center)

    def finger_bases(self, pose: Pose) -> np.ndarray:
        """The first joint of each finger's chain (the thumb's CMC, the others' MCP), (5, 3)
        in the camera frame: rigid with the palm, so only the global pose moves them (the
        same as those joints of :meth:`forward`, without its chains)."""
        p = self._base_p * (np.array([-1.0, 1.0, 1.0]) if self.mirrored else 1.0)
        G = self.global_transform(pose)
        return p @ G[:3, :3].T + G[:3, 3]

    #: how many of forward()'s results are kept: a frame's stages pose the same pose again
    #: (the refinement's result, its score, the search from it, the fit), 4 in 10 calls
    recent_poses = 4

    def forward(self, pose: Pose) -> Kinematics:
        """Joints, fingertips and bone transforms of ``pose`` in the camera frame.

        The result's arrays are read-only: the last few are shared by the callers that pose
        the same numbers again.
        """
        key = pose.palm_center.tobytes() + pose.rotation.tobytes() + pose.angles.tobytes()
        for k, kin in self._recent:
            if k == key:
                return kin
        bones, joints = self.local_transforms(pose.angles)
        G = self.global_transform(pose)
        if self.mirrored:   # x -> -x in the hand frame; bones conjugated to stay rotations
            bones = _MIRROR @ bones @ _MIRROR
            joints = joints * np.array([-1.0, 1.0, 1.0])
        kin = Kinematics(joints=joints @ G[:3, :3].T + G[:3, 3], bones=G @ bones)
        kin.joints.flags.writeable = kin.bones.flags.writeable = False
        self._recent = [(key, kin)] + self._recent[:self.recent_poses - 1]
        return kin

    # ---- skin
    def _build_pieces(self) -> list[Piece]:
        raw = self.table.raw
        s = self.shape.scale
        w = _across(self.shape)
        pts = [_ellipsoid_points(np.asarray(c) * s * w, np.asarray(r) * s * w) for c, r in raw["palm"]["blobs"]]
        pieces = [Piece("palm", LABELS["palm"], 0, _hull(np.vstack(pts)))]
        fa = raw["forearm"]
        a0, a1 = np.asarray(fa["start"]) * s, np.asarray(fa["end"]) * s
        r0, r1 = np.asarray(fa["radii_start"]) * s, np.asarray(fa["radii_end"]) * s
        pts = [_ellipsoid_points(a0, [r0[0], r0[1] * 0.6, r0[1]]),
               _ellipsoid_points(a1, [r1[0], r1[1] * 0.6, r1[1]])]
        # in the hand frame at zero wrist angles, where the forearm bone is the identity
        pieces.append(Piece("forearm", LABELS["forearm"], FOREARM_BONE, _hull(np.vstack(pts))))
        for i, f in enumerate(FINGERS):
            L, r = self.lengths[f], self.radii[f]
            for k in range(3):
                m = tapered_capsule(L[k], r[k], r[k + 1]) if k == 2 else \
                    _hull(np.vstack([_ellipsoid_points([0, 0, 0], [r[k]] * 3),
                                     _ellipsoid_points([0, L[k], 0], [r[k + 1]] * 3)]))
                pieces.append(Piece(f"{f}{k}", FINGER_LABEL[f], 1 + 3 * i + k, m))
        if self.mirrored:
            for p in pieces:
                v = p.mesh.vertices * np.array([-1.0, 1.0, 1.0])
                p.mesh = trimesh.Trimesh(v, p.mesh.faces[:, ::-1], process=False)
        return pieces

    @property
    def skin(self) -> "Skin":
        """All pieces flattened into one vertex/face list (built once, cached)."""
        if getattr(self, "_skin", None) is None:
            sizes = [len(p.mesh.vertices) for p in self.pieces]
            offsets = np.cumsum([0] + sizes[:-1])
            self._skin = Skin(
                vertices=np.vstack([p.mesh.vertices for p in self.pieces]),
                normals=np.vstack([p.mesh.vertex_normals for p in self.pieces]),
                faces=np.vstack([p.mesh.faces + o for p, o in zip(self.pieces, offsets)]),
                bone=np.concatenate([np.full(n, p.bone) for p, n in zip(self.pieces, sizes)]),
                label=np.concatenate([np.full(n, p.label, np.uint8) for p, n in zip(self.pieces, sizes)]),
            )
        return self._skin

    def posed_vertices(self, pose: Pose, bones: np.ndarray | None = None) -> np.ndarray:
        """Skin vertices (N, 3) in the camera frame: one rigid transform per bone."""
        return self.posed_skin(pose, bones, with_normals=False)[0]

    def posed_skin(self, pose: Pose, bones: np.ndarray | None = None, with_normals: bool = True):
        """Skin vertices (N, 3) and, if asked, their outward normals in the camera frame."""
        sk = self.skin
        B = np.take(self.forward(pose).bones if bones is None else bones, sk.bone, axis=0)
        verts = np.einsum("nij,nj->ni", B[:, :3, :3], sk.vertices) + B[:, :3, 3]
        normals = np.einsum("nij,nj->ni", B[:, :3, :3], sk.normals) if with_normals else None
        return verts, normals

    def mesh(self, pose: Pose) -> trimesh.Trimesh:
        """The posed skin as one mesh; ``mesh.vertex_attributes['label']`` holds part labels."""
        m = trimesh.Trimesh(self.posed_vertices(pose), self.skin.faces, process=False)
        m.vertex_attributes["label"] = self.skin.label
        return m


@dataclass
class Skin:
    """The skin as flat arrays, vertices in their bone's frame."""

    vertices: np.ndarray  # (N, 3)
    normals: np.ndarray   # (N, 3) outward unit normals
    faces: np.ndarray     # (F, 3)
    bone: np.ndarray      # (N,) bone index of each vertex
    label: np.ndarray     # (N,) part label of each vertex
