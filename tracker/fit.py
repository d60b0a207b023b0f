"""Does the posed model explain the depth? The label-free fit measure (beyond the paper).

The paper's loop never checks its pose against what the camera sees; model-based trackers that
work on real hands all do (Oikonomidis et al. 2011, Tagliasacchi et al. 2015, Taylor et al.
2016): the model must explain the data (*data to model*) and must not be where the data is not
(*model to data*). Both are measured here, exactly as ``docs/conventions.md`` defines them, so
that any recording, annotated or not, can be scored:

* the hand's points (:func:`segment_hand`): the readings within ``band_mm`` of the nearest
  reading that survives a 5 x 5 opening, the largest 8-connected blob of them whose nearest
  reading is within ``blob_near_mm`` of it, cut to ``cut_m`` from the blob's nearest point;
* data to model: the median distance of those points to the posed skin (:class:`SkinDistance`);
* model to data: the share of the posed palm and finger skin vertices whose pixel, dilated by
  ``slack_m``, holds no hand reading at or in front of the vertex plus ``behind_mm``;
* a frame fits when data to model < ``max_data_to_model_mm`` and model to data <
  ``max_model_to_data``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .camera import Intrinsics, backproject, project
from .config import FitConfig
from .kernels import grid_distances, nearest_skin
from .model import FINGER_LABEL, FINGERS, FOREARM_BONE, LABELS, HandModel, HandShape, Kinematics, Pose


@dataclass
class HandPoints:
    """The hand's readings in one frame (:func:`segment_hand`)."""

    mask: np.ndarray        # (H, W) bool
    depth_mm: np.ndarray    # (H, W) float32, the hand's readings, 0 elsewhere
    points: np.ndarray      # (N, 3) metres, camera frame
    pixels: np.ndarray      # (N, 2) (row, column)

    @property
    def found(self) -> bool:
        return len(self.points) > 0


def segment_hand(depth_mm: np.ndarray, K: Intrinsics, config: FitConfig = FitConfig()) -> HandPoints:
    """The hand as the nearest object, for the label-free fit (definition in the module doc).

    Parameters
    ----------
    depth_mm : (H, W) array
        Depth in mm, 0 = no reading.
    K : Intrinsics
        Of ``depth_mm``.
    config : FitConfig

    Returns
    -------
    HandPoints, empty when the frame has no reading that survives the opening.
    """
    d = np.asarray(depth_mm, np.float32)
    H, W = d.shape
    valid = d > 0
    inf = np.float32(np.inf)
    far = np.where(valid, d, inf)
    k = config.opening_px
    # the opening keeps near readings only where a k x k block of them is: its nearest
    # surviving reading is the least of the k x k maxima of depth
    z_near = float(cv2.dilate(far, np.ones((k, k), np.uint8)).min())
    empty = HandPoints(np.zeros((H, W), bool), np.zeros((H, W), np.float32),
                       np.empty((0, 3)), np.empty((0, 2), int))
    if not np.isfinite(z_near):
        return empty
    band = valid & (d <= z_near + config.band_mm)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(band.astype(np.uint8), connectivity=8)
    flat = lab.ravel()
    nearest = np.full(n, np.inf)
    np.minimum.at(nearest, flat, far.ravel())
    area = stats[:, cv2.CC_STAT_AREA].astype(float)
    area[0] = -1.0
    area[nearest > z_near + config.blob_near_mm] = -1.0
    best = int(np.argmax(area))
    if area[best] <= 0:
        return empty
    blob = (lab == best)
    i = int(np.argmin(np.where(blob, far, inf)))
    v, u = divmod(i, W)
    near = backproject(u, v, float(d[v, u]) * 1e-3, K)
    return region_points(d, blob, K, near, config.cut_m)


# --------------------------------------------------------------------------- skin distance

def capsule_distance(points: np.ndarray, a: np.ndarray, ab: np.ndarray, l2: np.ndarray,
                     r0: np.ndarray, dr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N, S) of points (N, 3) to S tapered capsules, and the position t in
    [0, 1] of the nearest point along each axis (N, S). Capsule s runs from a[s] along ab[s]
    (|ab[s]|^2 = l2[s]), its radius r0[s] + t dr[s].

    |p - a - t ab|^2 = |p - a|^2 - 2 t (p - a).ab + t^2 |ab|^2, from two matrix products (a
    few (N, S) arrays instead of (N, S, 3) ones). The expansion of |p - a|^2 loses precision
    far from the origin: give points and starts about a nearby centre.
    """
    p_ab = points @ ab.T - np.einsum("sk,sk->s", a, ab)               # (p - a) . ab
    t = np.clip(p_ab / l2, 0.0, 1.0)
    pa2 = np.einsum("nk,nk->n", points, points)[:, None] - 2.0 * (points @ a.T) + \
        np.einsum("sk,sk->s", a, a)
    axis_d = np.sqrt(np.maximum(pa2 - t * (2.0 * p_ab - t * l2), 0.0))
    return axis_d - (r0 + t * dr), t


def _piece_samples(piece, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points about ``spacing_m`` apart on a skin piece (its bone's frame), with the piece's
    vertices, and their outward normals."""
    import trimesh

    count = int(np.ceil(piece.mesh.area / spacing_m ** 2))
    x, face = trimesh.sample.sample_surface(piece.mesh, count, seed=0)
    return (np.vstack([np.asarray(x), piece.mesh.vertices]),
            np.vstack([piece.mesh.face_normals[face], piece.mesh.vertex_normals]))


class DistanceGrid:
    """Signed distance to one rigid skin piece, tabulated on a grid of its bone's frame.

    Built once from a dense surface sample (``spacing_m`` apart): each grid node holds its
    distance to the nearest sample, negative inside (the sample's outward normal faces away);
    a lookup is trilinear, and the outward normal is the interpolated gradient. Points
    outside the grid get inf.

    Parameters
    ----------
    piece : tracker.model.Piece
    spacing_m : float
        Of the surface sample.
    step_m : float
        Of the grid.
    margin_m : float
        The grid reaches this far beyond the piece.
    y_range : (float, float), optional
        Only this span of the bone frame's y (the forearm's end near the wrist).
    """

    def __init__(self, piece, spacing_m: float, step_m: float, margin_m: float,
                 y_range: tuple[float, float] | None = None):
        x, n = _piece_samples(piece, spacing_m)
        self.samples, self.normals = x, n
        self.tree = cKDTree(x, leafsize=32)
        lo, hi = piece.mesh.bounds[0] - margin_m, piece.mesh.bounds[1] + margin_m
        if y_range is not None:
            lo[1], hi[1] = max(lo[1], y_range[0]), min(hi[1], y_range[1])
        self.origin, self.step = lo, step_m
        axes = [np.arange(lo[k], hi[k] + step_m, step_m) for k in range(3)]
        G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        d, i = self.tree.query(G, workers=-1)
        inside = np.einsum("ij,ij->i", G - x[i], n[i]) < 0
        self.shape = tuple(len(a) for a in axes)
        values = np.where(inside, -d, d).reshape(self.shape)
        # value and gradient of each node side by side, so that a lookup gathers them at once;
        # ``values`` and ``grad`` are views of that table
        self._table = np.concatenate([values[..., None], np.stack(np.gradient(values, step_m), -1)],
                                     -1).reshape(-1, 4)
        self.values = self._table[:, 0].reshape(self.shape)
        self.grad = self._table[:, 1:].reshape(*self.shape, 3)
        corners = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)])
        self._corners = corners.astype(bool)                          # (8, 3): far side of each axis
        self._corner_offsets = (corners[:, 0] * self.shape[1] + corners[:, 1]) * self.shape[2] + corners[:, 2]
        self._top = np.array(self.shape) - 1

    def lookup(self, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (N,) and unit outward normal (N, 3) at points of the bone frame."""
        f = (local - self.origin) / self.step
        i0 = np.floor(f).astype(int)
        # (column by column: numpy reduces a length-3 axis slowly)
        top = self._top
        ok = (i0[:, 0] >= 0) & (i0[:, 0] < top[0]) & (i0[:, 1] >= 0) & (i0[:, 1] < top[1]) & \
            (i0[:, 2] >= 0) & (i0[:, 2] < top[2])
        every = ok.all()
        if not every:
            i0, f = i0[ok], f[ok]
        w = f - i0
        # the 8 corners of each point's cell at once: flat indices and trilinear weights
        base = (i0[:, 0] * self.shape[1] + i0[:, 1]) * self.shape[2] + i0[:, 2]
        # (np.take: several times quicker than fancy indexing for a gather of rows)
        vals = np.take(self._table, base[:, None] + self._corner_offsets, axis=0)   # (N, 8, 4)
        wc = np.where(self._corners[None, :, 0], w[:, None, 0], 1.0 - w[:, None, 0]) * \
            np.where(self._corners[None, :, 1], w[:, None, 1], 1.0 - w[:, None, 1]) * \
            np.where(self._corners[None, :, 2], w[:, None, 2], 1.0 - w[:, None, 2])
        dg = np.einsum("nc,nck->nk", wc, vals)                        # (N, 4): distance, gradient
        gk = dg[:, 1:] / np.maximum(np.sqrt(np.einsum("nk,nk->n", dg[:, 1:], dg[:, 1:])), 1e-12)[:, None]
        if every:
            return dg[:, 0], gk
        d = np.full(len(local), np.inf)
        g = np.zeros((len(local), 3))
        d[ok], g[ok] = dg[:, 0], gk
        return d, g


@lru_cache(maxsize=4)
def _grids(hand: str, spacing_m: float, step_m: float) -> tuple[DistanceGrid, ...]:
    """The palm's and the forearm's distance grids of a hand of scale 1 (built once a side:
    they scale with the hand, as distances do)."""
    model = HandModel(HandShape(hand=hand))
    w = model.wrist[1]
    out = []
    for pc in model.pieces:
        if pc.bone == 0:
            out.append(DistanceGrid(pc, spacing_m, step_m, SkinDistance.grid_margin_m))
        elif pc.bone == FOREARM_BONE:
            # the forearm only near the wrist: the hand's points reach no farther; a smooth
            # cylinder, twice as coarse (a quarter of the start-up time it took at the palm's)
            c = SkinDistance.forearm_coarsening
            out.append(DistanceGrid(pc, c * spacing_m, c * step_m, SkinDistance.grid_margin_m,
                                    (w - SkinDistance.forearm_reach_m, w + SkinDistance.grid_margin_m)))
    return tuple(out)


class SkinDistance:
    """Distances of points to a model's posed skin.

    The finger phalanges are tapered capsules (:func:`tracker.model.tapered_capsule`): the
    distance to one is that to its axis segment less the radius interpolated along it, exact
    up to the mesh's facets. The palm and the forearm are rigid pieces of other shapes: each
    has a signed-distance grid in its bone's frame (:class:`DistanceGrid`), and beyond the
    grids the distance to their dense samples.

    Parameters
    ----------
    model : HandModel
    spacing_m : float
        Spacing of the palm and forearm samples.
    step_m : float
        Of the distance grids.
    """

    #: the grids reach this far beyond the palm and forearm, and the forearm's this far from
    #: the wrist (m, at scale 1; the grids are a scale-1 hand's, looked up at x / axis_scale)
    grid_margin_m = 0.02
    forearm_reach_m = 0.22
    #: the forearm's samples and grid are this many times coarser than the palm's
    forearm_coarsening = 2

    def __init__(self, model: HandModel, spacing_m: float = 0.0015, step_m: float = 0.0025):
        self.model = model
        # the rigid pieces that are not capsules: the palm (bone 0) and the forearm
        self.rigid = [pc for pc in model.pieces if pc.bone in (0, FOREARM_BONE)]
        self.grids = _grids(model.shape.hand, spacing_m, step_m)
        # each rigid piece's grid is a scale-1 hand's, scaled along its frame's axes: the palm
        # also across by its width (HandShape.palm_width)
        s, w = model.shape.scale, model.shape.palm_width
        self.axis_scale = np.array([[s * w, s, s] if pc.bone == 0 else [s, s, s] for pc in self.rigid])
        r = np.array([model.radii[f] for f in FINGERS])              # (5, 4)
        L = np.array([model.lengths[f] for f in FINGERS])            # (5, 3)
        self.r0 = r[:, :3].ravel()                                   # (15,)
        self.r1 = r[:, 1:].ravel()
        # the distal capsule's far sphere touches the fingertip, so its axis ends short of it
        self.seg_len = L.copy()
        self.seg_len[:, 2] = np.maximum(L[:, 2] - r[:, 3], 1e-4)
        self.seg_len = self.seg_len.ravel()
        # the rigid pieces' grids, packed for tracker.kernels.nearest_skin
        g = self.grids
        self.rigid_bones = np.array([pc.bone for pc in self.rigid], np.int64)   # of self.rigid
        self._grid_pack = (np.array([x.origin for x in g]), np.array([x.step for x in g], float),
                           np.array([x.shape for x in g], np.int64),
                           np.ascontiguousarray(np.vstack([x._table for x in g])),
                           np.cumsum([0] + [len(x._table) for x in g[:-1]]).astype(np.int64))

    def segments(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """Start points and axis vectors (15, 3) of the 15 phalanx capsules of a pose."""
        B = kin.bones[1:FOREARM_BONE]                                 # (15, 4, 4)
        return B[:, :3, 3], B[:, :3, 1] * self.seg_len[:, None]

    def finger_distance(self, points: np.ndarray, kin: Kinematics):
        """Signed distance (N, 15) of points to each phalanx surface, and the position t in
        [0, 1] of the nearest point along each axis (N, 15)."""
        a, ab = self.segments(kin)
        return capsule_distance(points, a, ab, self.seg_len ** 2, self.r0, self.r1 - self.r0)

    def rigid_distance(self, points: np.ndarray, kin: Kinematics):
        """Signed distance (R, N) of points to each rigid piece (palm, forearm; inf beyond its
        grid) and the outward normal there (R, N, 3), camera frame."""
        d = np.empty((len(self.rigid), len(points)))
        n = np.empty((len(self.rigid), len(points), 3))
        for r, (pc, grid) in enumerate(zip(self.rigid, self.grids)):
            B, D = kin.bones[pc.bone], self.axis_scale[r]
            dl, nl = grid.lookup((points - B[:3, 3]) @ B[:3, :3] / D)
            if D[0] == D[1] == D[2]:              # a uniform scale: distances scale with it
                d[r], n[r] = dl * D[0], nl @ B[:3, :3].T
                continue
            m = nl / D                            # (tracker.kernels: the scaled piece's normal)
            length = np.maximum(np.linalg.norm(m, axis=1), 1e-12)
            d[r], n[r] = dl / length, (m / length[:, None]) @ B[:3, :3].T
        return d, n

    def rigid_only_distance(self, points: np.ndarray, kin: Kinematics) -> np.ndarray:
        """:meth:`rigid_distance`'s distances (R, N) alone (tracker.kernels)."""
        B = kin.bones[self.rigid_bones]
        return grid_distances(np.ascontiguousarray(points, float), B[:, :3, :3], B[:, :3, 3],
                              self.axis_scale, *self._grid_pack)

    def nearest(self, points: np.ndarray, kin: Kinematics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each point's signed distance (N,) to the nearest piece of skin (a phalanx capsule
        or, when nearer than every capsule, a rigid piece), the outward normal there (N, 3)
        and that piece's bone (N,): :meth:`finger_distance` and :meth:`rigid_distance`'s
        nearest, in one compiled loop (tracker.kernels)."""
        a, ab = self.segments(kin)
        B = kin.bones[self.rigid_bones]
        return nearest_skin(np.ascontiguousarray(points, float), a, ab, self.seg_len ** 2, self.r0,
                            self.r1 - self.r0, B[:, :3, :3], B[:, :3, 3], self.axis_scale,
                            *self._grid_pack, self.rigid_bones)

    def distance(self, points: np.ndarray, pose: Pose, kin: Kinematics | None = None) -> np.ndarray:
        """Unsigned distance (N,) of points (N, 3) to the posed skin."""
        kin = kin or self.model.forward(pose)
        d = np.abs(self.finger_distance(points, kin)[0]).min(1)
        d = np.minimum(d, np.abs(self.rigid_distance(points, kin)[0]).min(0))
        # beyond every grid and far from the fingers: the nearest palm or forearm sample
        far = d > self.grid_margin_m
        for pc, grid, D in zip(self.rigid, self.grids, self.axis_scale) if far.any() else ():
            B = kin.bones[pc.bone]
            local = (points[far] - B[:3, 3]) @ B[:3, :3] / D
            d[far] = np.minimum(d[far], grid.tree.query(local)[0] * D.min())
        return d


# --------------------------------------------------------------------------- the measure

@dataclass
class Fit:
    """How well a pose explains one frame (module doc)."""

    data_to_model_mm: float      # median distance of the hand's points to the skin
    model_to_data: float         # share (0..1) of palm and finger skin vertices where no hand is
    ok: bool
    #: share (0..1) of the hand's points farther than FitConfig.unexplained_mm from the skin
    unexplained: float = 0.0

    def to_json(self) -> dict:
        return {"data_to_model_mm": round(float(self.data_to_model_mm), 3),
                "model_to_data": round(float(self.model_to_data), 4), "ok": bool(self.ok),
                "unexplained": round(float(self.unexplained), 4)}

    def holds(self, config: FitConfig = FitConfig()) -> bool:
        """The frame fits and the model leaves at most ``max_unexplained`` of the hand's
        points unexplained (the tracker's test of a frame, FitConfig)."""
        return bool(self.ok and self.unexplained <= config.max_unexplained)

    @classmethod
    def none(cls) -> "Fit":
        """No pose (no hand found) against a frame: nothing is explained."""
        return cls(float("inf"), 1.0, False, 1.0)


def free_space_depth(hand_depth_mm: np.ndarray, slack_px: int) -> np.ndarray:
    """The nearest hand reading within ``slack_px`` of each pixel (mm; inf where none)."""
    far = np.where(hand_depth_mm > 0, hand_depth_mm, np.inf).astype(np.float32)
    if slack_px <= 0:
        return far
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * slack_px + 1, 2 * slack_px + 1))
    return cv2.erode(far, disk)


def model_to_data_share(vertices: np.ndarray, near_mm: np.ndarray, K: Intrinsics,
                        behind_mm: float) -> float:
    """Share of ``vertices`` (N, 3) whose pixel holds no reading of ``near_mm`` (the output of
    :func:`free_space_depth`) at or in front of the vertex plus ``behind_mm``."""
    uv = np.rint(project(vertices, K)).astype(int)
    H, W = near_mm.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H) & (vertices[:, 2] < 0)
    seen = np.full(len(vertices), np.inf)
    seen[inside] = near_mm[uv[inside, 1], uv[inside, 0]]
    return float(np.mean(~(seen <= -vertices[:, 2] * 1e3 + behind_mm)))


class FitMeasure:
    """The label-free fit of poses of one model (module doc).

    Parameters
    ----------
    model : HandModel
    config : FitConfig
    """

    def __init__(self, model: HandModel, config: FitConfig = FitConfig()):
        self.model = model
        self.cfg = config
        self.skin = SkinDistance(model, config.sample_spacing_m, config.grid_step_m)
        lab = model.skin.label
        self._hand_vertices = (lab >= LABELS["palm"]) & (lab <= LABELS["pinky"])

    def slack_px(self, hand: HandPoints, K: Intrinsics) -> int:
        """``slack_m`` in pixels at the hand's median depth."""
        z = float(np.median(-hand.points[:, 2]))
        return int(round(self.cfg.slack_m * K.fx / max(z, 1e-3)))

    def measure(self, pose: Pose | None, hand: HandPoints, K: Intrinsics,
                max_points: int | None = None, distances: np.ndarray | None = None,
                kin: Kinematics | None = None) -> Fit:
        """The fit of ``pose`` to the hand points of one frame.

        ``max_points`` evenly subsamples the hand's points for data to model (the tracker's
        per-frame use; the median hardly moves); ``distances`` gives them instead, when
        already known (the refinement's, of a sample of the hand's points, m); ``kin`` is
        ``pose``'s kinematics, when already computed.
        """
        if pose is None or not hand.found:
            return Fit.none()
        cfg = self.cfg
        kin = self.model.forward(pose) if kin is None else kin
        if distances is None:
            pts = hand.points
            if max_points and len(pts) > max_points:
                pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
            distances = self.skin.distance(pts, pose, kin)
        d2m = float(np.median(distances)) * 1e3
        verts = self.model.posed_vertices(pose, kin.bones)[self._hand_vertices]
        near = free_space_depth(hand.depth_mm, self.slack_px(hand, K))
        m2d = model_to_data_share(verts, near, K, cfg.behind_mm)
        return Fit(d2m, m2d, d2m < cfg.max_data_to_model_mm and m2d < cfg.max_model_to_data,
                   float(np.mean(np.abs(distances) > cfg.unexplained_mm * 1e-3)))


def reference_pieces(depth_mm: np.ndarray, mask: np.ndarray, reference, tol_mm: float = 30.0,
                     near_px: int = 4, max_px: int = 400, jump_mm: float = 25.0) -> np.ndarray:
    """The readings outside ``mask`` that a model ``reference`` (a Rendering of the last pose,
    aligned to this frame) shows to be the hand's: those within ``near_px`` of its fingers'
    pixels and within ``tol_mm`` of their depths, and the pieces of the frame (split where the
    depth steps by ``jump_mm``) they lie in, up to ``max_px`` pixels each.

    A finger seen past another one, more than a depth step behind it (a palm tilted away), is
    an object of its own to the detector; without it the hand's points lack that finger's tip.
    """
    from .detect import depth_steps

    d = np.asarray(depth_mm, np.float32)
    fingers = np.isin(reference.labels, list(FINGER_LABEL.values())).astype(np.uint8)
    k = np.ones((2 * near_px + 1,) * 2, np.uint8)
    near = cv2.dilate(fingers, k) > 0
    far_mm = cv2.dilate(np.where(fingers > 0, reference.depth_mm, 0).astype(np.float32), k)
    near_mm = -cv2.dilate(np.where(fingers > 0, -reference.depth_mm, -1e6).astype(np.float32), k)
    seeds = near & (d > 0) & ~mask & (d > near_mm - tol_mm) & (d < far_mm + tol_mm)
    if not seeds.any():
        return seeds
    valid = d > 0
    pieces = (valid & ~mask & ~depth_steps(d, valid, jump_mm)).astype(np.uint8)
    n, comp = cv2.connectedComponents(pieces, connectivity=8)
    ids = np.unique(comp[seeds & (pieces > 0)])      # labels of pieces' pixels: never 0
    if not len(ids):                # only readings on depth steps: edge noise, not a piece
        return np.zeros_like(seeds)
    ids = ids[np.bincount(comp.ravel(), minlength=n)[ids] <= max_px]
    return seeds | np.isin(comp, ids)


def region_points(depth_mm: np.ndarray, mask: np.ndarray, K: Intrinsics, center: np.ndarray,
                  radius_m: float) -> HandPoints:
    """The readings of ``mask`` within ``radius_m`` (3D) of ``center``: the tracker's own hand
    (the detected object around the detected palm; the label-free measure's segmentation,
    :func:`segment_hand`, takes the nearest object instead)."""
    d = np.asarray(depth_mm, np.float32)
    H, W = d.shape
    idx = np.flatnonzero((mask & (d > 0)).ravel())
    v, u = np.divmod(idx, W)
    pts = backproject(u, v, d.ravel()[idx].astype(np.float64) * 1e-3, K)
    off = pts - np.asarray(center, float)
    keep = np.einsum("ij,ij->i", off, off) <= radius_m ** 2
    idx, pts = idx[keep], pts[keep]
    m = np.zeros(H * W, bool)
    m[idx] = True
    hd = np.zeros(H * W, np.float32)
    hd[idx] = d.ravel()[idx]
    return HandPoints(m.reshape(H, W), hd.reshape(H, W), pts, np.stack([idx // W, idx % W], 1))
