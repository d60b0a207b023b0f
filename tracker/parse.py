"""Spatial-temporal hand parsing (paper section 6): a part label for every hand pixel.

At frame k the model at the previous pose phi^(k-1) is coarsely aligned to the observed cloud
F_V by ICP, and rendered to the reference depth F_D^ref and labels F_L^ref. The palm is found
first by three criteria (reference label, depth agreement, geodesic distance from the palm
centre); every other pixel gets the finger label that maximizes the naive Bayes posterior of
eq. (5): the prior and a 2D Gaussian position likelihood from F_L^ref, times the metric
exponential of eq. (6) on the sign vectors D_F(p) to the finger-edge lines A_F (eqs. 3, 4).

Modes: ``"paper"`` (eq. 5 with D_F), ``"no-df"`` (eq. 5 without D_F, Table 1's second row) and
``"ours"``: all six parts compete at once, with a likelihood of each pixel's 3D distance to the
aligned model's surface of that part in place of the position prior's guesswork (see README).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .camera import Intrinsics, backproject, project
from .config import ParseConfig
from .detect import Detection
from .graph import point_graph
from .model import LABELS, HandModel, Pose, euler_to_matrix, matrix_to_euler, rotation_angle
from .render import Renderer, Rendering, render_window

MODES = ("paper", "no-df", "ours")
PALM = LABELS["palm"]
FINGER_LABELS = np.array([LABELS[f] for f in ("thumb", "index", "middle", "ring", "pinky")])


@dataclass
class ParseContext:
    """Everything the classifiers share for one frame (computed once, used by every mode)."""

    det: Detection
    pose: Pose                 # the reference pose after ICP
    reference: Rendering       # F_D^ref, F_L^ref of the aligned model
    palm: np.ndarray           # (N,) bool, palm by the three criteria, over det.pixels
    forearm: np.ndarray        # (N,) bool, wrist pixels before the cut (reference forearm)
    geodesic: np.ndarray       # (N,) geodesic distance from the palm centre over the palm
                               # candidates (m; inf elsewhere)
    cfg: ParseConfig
    timing: dict = field(default_factory=dict)
    _lines: np.ndarray | None = None
    _signs: np.ndarray | None = None

    # the feature lines and D_F are only needed by the paper's classifier: made when first used
    @property
    def lines(self) -> np.ndarray:
        """(M, 4) feature lines A_F (u0, v0, u1, v1)."""
        if self._lines is None:
            t = time.perf_counter()
            self._lines = feature_lines(self.det.mask, self.det, self.cfg)
            self.timing["lines"] = self.timing.get("lines", 0.0) + (time.perf_counter() - t) * 1e3
        return self._lines

    @property
    def signs(self) -> np.ndarray:
        """(N, M) int8, D_F of every hand pixel (eq. 3); 0 on the palm."""
        if self._signs is None:
            lines = self.lines
            t = time.perf_counter()
            v, u = self.det.pixels.T
            rest = ~self.palm
            self._signs = np.zeros((len(u), len(lines)), np.int8)
            self._signs[rest] = sign_vectors(np.stack([u[rest], v[rest]], 1).astype(np.float32),
                                             lines.astype(np.float32), self.cfg.line_span_margin)
            self.timing["lines"] += (time.perf_counter() - t) * 1e3
        return self._signs


@dataclass
class Parsing:
    labels: np.ndarray         # (H, W) uint8 part labels of U_H (1..7), 0 elsewhere
    context: ParseContext
    exemplars: dict            # label -> pixel index of the exemplar p_i


# --------------------------------------------------------------------------- ICP

def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimizing sum |R src + t - dst|^2."""
    cs, cd = src.sum(0) / len(src), dst.sum(0) / len(dst)        # (np.mean, without its overhead)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    V, Ut = Vt.T, U.T
    M = V @ Ut
    det = M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0]) \
        + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
    R = (V * np.array([1.0, 1.0, np.sign(det)])) @ Ut             # V diag(1, 1, sign det) U^T
    return R, cd - R @ cs


def icp(src: np.ndarray, tree: cKDTree, dst: np.ndarray, iterations: int, max_pair: float):
    """Point-to-point ICP (Besl & McKay 1992) of ``src`` onto the points of ``tree``."""
    R, t = np.eye(3), np.zeros(3)
    for _ in range(iterations):
        moved = src @ R.T + t
        dist, idx = tree.query(moved, distance_upper_bound=max_pair)
        ok = np.isfinite(dist)
        if ok.sum() < 10:
            break
        dR, dt = kabsch(moved[ok], dst[idx[ok]])
        R, t = dR @ R, dR @ t + dt
        if np.linalg.norm(dt) < 1e-4 and rotation_angle(dR) < 1e-3:
            break
    return R, t


# --------------------------------------------------------------------------- feature lines

def feature_lines(mask: np.ndarray, det: Detection, cfg: ParseConfig) -> np.ndarray:
    """A_F: the straight pieces of the hand contour along the fingers (paper section 6).

    The contour polygon's edges longer than ``line_min_px`` whose middle lies outside the palm
    circle and before the forearm cut; they follow the fingers' sides.
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 4))
    poly = cv2.approxPolyDP(max(contours, key=len), cfg.line_epsilon_px, True)[:, 0, :].astype(float)
    seg = np.hstack([poly, np.roll(poly, -1, axis=0)])
    mid = (seg[:, :2] + seg[:, 2:]) / 2 - det.palm_px
    keep = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) >= cfg.line_min_px
    keep &= np.hypot(mid[:, 0], mid[:, 1]) > det.palm_radius_px
    if det.forearm_dir is not None:
        keep &= mid @ det.forearm_dir < det.palm_radius_px
    return seg[keep]


def sign_vectors(pixels_uv: np.ndarray, lines: np.ndarray, margin: float) -> np.ndarray:
    """D_F(p) of eq. (3): the side of each feature line every pixel lies on (+1 / -1).

    The sign of the signed distance to a segment is defined where the pixel projects onto the
    segment (its span widened by ``margin`` of its length); elsewhere it is 0.
    """
    if len(lines) == 0:
        return np.zeros((len(pixels_uv), 0), np.int8)
    px, py = pixels_uv[:, :1], pixels_uv[:, 1:]                  # (N, 1)
    ax, ay = lines[None, :, 0], lines[None, :, 1]                # (1, M)
    bx, by = lines[None, :, 2] - ax, lines[None, :, 3] - ay      # segment vectors
    apx, apy = px - ax, py - ay                                  # (N, M)
    t = (apx * bx + apy * by) / np.maximum(bx * bx + by * by, 1e-9)
    s = np.sign(bx * apy - by * apx).astype(np.int8)
    s[(t < -margin) | (t > 1 + margin)] = 0
    return s


# --------------------------------------------------------------------------- the parser

class HandParser:
    """Labels the pixels of a detected hand given the previous pose (paper section 6).

    Parameters
    ----------
    intrinsics : Intrinsics
    model : HandModel
    config : ParseConfig
    """

    def __init__(self, intrinsics: Intrinsics, model: HandModel, config: ParseConfig = ParseConfig()):
        self.K = intrinsics
        self.model = model
        self.cfg = config
        s = config.reference_downscale
        self._ref_K = intrinsics if s == 1 else intrinsics.scaled(intrinsics.width // s, intrinsics.height // s)
        self.renderer = Renderer(self._ref_K, model, cull=True)

    def close(self) -> None:
        self.renderer.close()

    def set_model(self, model: HandModel) -> None:
        """Parse against another hand (size or side) from now on."""
        if model is not self.model:
            self.model = model
            self.renderer.set_model(model)

    # ---- shared part
    def prepare(self, det: Detection, ref_pose: Pose) -> ParseContext:
        """ICP, reference rendering and palm criteria for one frame (the feature lines follow
        when first asked for)."""
        cfg = self.cfg
        timing = {}
        t0 = time.perf_counter()
        pose, verts = self._align(det, ref_pose)
        t1 = time.perf_counter()
        ref = self._reference(verts)
        t2 = time.perf_counter()
        v, u = det.pixels.T
        # palm: (1) reference label, (2) depth agreement, (3) geodesic distance from the centre
        dz = np.abs(det.depth_mm[v, u] - ref.depth_mm[v, u])
        cand = (ref.labels[v, u] == PALM) & (dz < cfg.palm_depth_mm)          # criteria 1, 2
        # criterion 3 on the graph of the candidates (the geodesic from the palm centre to a
        # palm pixel runs over the palm; paths through the fingers are longer anyway)
        geo = np.full(len(v), np.inf)
        if cand.any():
            # (the detection's pixels are in row-major order: vertex i is candidate i)
            graph = point_graph(det.pixels[cand], det.points[cand], det.mask.shape, cfg.edge_max_m)
            geo[cand] = graph.geodesic(graph.nearest_vertex(det.palm_px),
                                       limit=cfg.palm_geodesic_m * self.model.shape.scale)
        palm = cand & (geo < cfg.palm_geodesic_m * self.model.shape.scale)
        # beyond the paper: the bit of wrist left before the forearm cut, where the reference
        # shows forearm at the same depth, is forearm (not a finger) in every mode
        forearm = (ref.labels[v, u] == LABELS["forearm"]) & (dz < cfg.palm_depth_mm) & ~palm
        t3 = time.perf_counter()
        timing.update(icp=(t1 - t0) * 1e3, reference=(t2 - t1) * 1e3, palm=(t3 - t2) * 1e3)
        return ParseContext(det=det, pose=pose, reference=ref, palm=palm, forearm=forearm, geodesic=geo,
                            cfg=cfg, timing=timing)

    def _reference(self, verts: np.ndarray) -> Rendering:
        """F_D^ref and F_L^ref of the aligned skin ``verts`` at the camera's resolution, with
        the labelled pixels and their points (row-major order)."""
        K, s = self.K, self.cfg.reference_downscale
        if s != 1:
            r = self.renderer.render(None, with_points=False, vertices=verts)
            size = (K.width, K.height)
            return self._labelled(cv2.resize(r.depth_mm, size, interpolation=cv2.INTER_NEAREST),
                                  cv2.resize(r.labels, size, interpolation=cv2.INTER_NEAREST))
        # only the window of the image the model covers is rendered (and read back)
        uv = project(verts[verts[:, 2] < -1e-3], K)
        if not len(uv) or not np.isfinite(uv).all():
            r = self.renderer.render(None, with_points=False, vertices=verts)
            return self._labelled(r.depth_mm, r.labels)
        lo, hi = np.floor(uv.min(0)), np.ceil(uv.max(0))
        if (hi < 0).any() or lo[0] >= K.width or lo[1] >= K.height:
            window = (0, 0, 32, 32)                            # out of view: an empty window
        else:
            window = render_window(uv, K)
        r = self.renderer.render(None, with_points=False, vertices=verts, window=window)
        u0, v0, w, h = window
        depth = np.zeros((K.height, K.width), np.float32)
        labels = np.zeros((K.height, K.width), np.uint8)
        depth[v0:v0 + h, u0:u0 + w], labels[v0:v0 + h, u0:u0 + w] = r.depth_mm, r.labels
        return self._labelled(depth, labels, r.depth_mm, r.labels, (u0, v0))

    def _labelled(self, depth, labels, win_depth=None, win_labels=None, origin=(0, 0)) -> Rendering:
        """A Rendering of ``depth``, ``labels`` with the points of its labelled pixels, found in
        the window ``win_*`` at ``origin`` (u0, v0) when given (the rest is empty)."""
        win_depth = depth if win_depth is None else win_depth
        win_labels = labels if win_labels is None else win_labels
        flat = np.flatnonzero(win_labels)                     # (quicker than a 2D nonzero)
        rv, ru = np.divmod(flat, win_labels.shape[1])
        rv, ru = rv + origin[1], ru + origin[0]
        points = backproject(ru, rv, win_depth.ravel()[flat] * 1e-3, self.K)
        return Rendering(depth_mm=depth, labels=labels, points=points, pixels=np.stack([rv, ru], 1))

    def _align(self, det: Detection, ref_pose: Pose) -> tuple[Pose, np.ndarray]:
        """Coarse ICP of the model's camera-facing skin at ``ref_pose`` onto F_V.

        Returns the aligned pose and the aligned skin vertices (ready to render).
        """
        cfg = self.cfg
        sk = self.model.skin
        verts, normals = self.model.posed_skin(ref_pose)
        facing = ((normals * -verts).sum(1) > 0) & (sk.label != LABELS["forearm"])
        src = verts[facing]
        if len(src) > cfg.icp_points:
            src = src[np.linspace(0, len(src) - 1, cfg.icp_points).astype(int)]
        dst = det.points[::cfg.icp_target_stride]
        if len(dst) < 20 or len(src) < 20:
            return ref_pose.copy(), verts
        tree = cKDTree(dst, balanced_tree=False, compact_nodes=False)   # (quicker to build)
        R, t = icp(src, tree, dst, cfg.icp_iterations, cfg.icp_max_pair_m)
        out = ref_pose.copy()
        out.rotation = matrix_to_euler(R @ euler_to_matrix(*ref_pose.rotation))
        out.palm_center = R @ ref_pose.palm_center + t
        return out, verts @ R.T + t

    # ---- classification
    def classify(self, ctx: ParseContext, mode: str = "paper") -> Parsing:
        """Labels of every hand pixel by ``mode`` (one of :data:`MODES`)."""
        if mode not in MODES:
            raise ValueError(f"unknown parsing mode {mode!r}; choose one of {', '.join(MODES)}")
        t0 = time.perf_counter()
        det = ctx.det
        v, u = det.pixels.T
        uv = np.stack([u, v], 1).astype(float)
        if mode == "ours":
            lab, exemplars = self._classify_ours(ctx, uv), {}
        else:
            lab, exemplars = self._classify_paper(ctx, uv, use_df=(mode == "paper"))
        lab = np.where(ctx.forearm, LABELS["forearm"], lab).astype(np.uint8)
        labels = np.zeros(det.mask.shape, np.uint8)
        labels[v, u] = lab
        ctx.timing[f"classify_{mode}"] = (time.perf_counter() - t0) * 1e3
        return Parsing(labels=labels, context=ctx, exemplars=exemplars)

    @staticmethod
    def _gaussians(ref: Rendering, classes: np.ndarray, nonzero=None):
        """Prior, mean and covariance of each class's pixel coordinates in F_L^ref (eq. 5).

        ``nonzero``: (rows, columns) of the labelled reference pixels, when already known.
        """
        rv, ru = np.nonzero(ref.labels) if nonzero is None else nonzero
        rl = ref.labels[rv, ru]
        ru, rv = ru.astype(float), rv.astype(float)
        n = np.bincount(rl, minlength=8).astype(float)
        su, sv = np.bincount(rl, ru, 8), np.bincount(rl, rv, 8)
        suu, svv, suv = np.bincount(rl, ru * ru, 8), np.bincount(rl, rv * rv, 8), np.bincount(rl, ru * rv, 8)
        total = n[classes].sum()
        c = np.asarray(classes)[n[classes] >= 3]
        nc = n[c]
        mu = np.stack([su[c], sv[c]], 1) / nc[:, None]
        cov = np.stack([np.stack([suu[c], suv[c]], 1), np.stack([suv[c], svv[c]], 1)], 1) / nc[:, None, None] \
            - mu[:, :, None] * mu[:, None, :]
        cov = cov * nc[:, None, None] / (nc - 1)[:, None, None] + np.eye(2)    # unbiased; one-pixel floor
        return {int(k): (nc[i] / total, mu[i], cov[i]) for i, k in enumerate(c)}

    @staticmethod
    def _log_gauss(uv: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """Log density (up to a constant) of pixels ``uv`` (N, 2) under one Gaussian (mean (2,),
        cov (2, 2)), or under several at once (means (K, 2), covs (K, 2, 2): (N, K))."""
        inv = np.linalg.inv(cov)
        x, y = uv[:, :1] - mean[..., 0], uv[:, 1:] - mean[..., 1]
        q = inv[..., 0, 0] * x * x + (inv[..., 0, 1] + inv[..., 1, 0]) * x * y + inv[..., 1, 1] * y * y
        out = -0.5 * q - 0.5 * np.log(np.linalg.det(cov))
        return out[:, 0] if np.ndim(mean) == 1 else out

    def _classify_paper(self, ctx: ParseContext, uv: np.ndarray, use_df: bool):
        """Eq. (5) over the five fingers for the pixels not identified as palm."""
        cfg, det, ref = self.cfg, ctx.det, ctx.reference
        lab = np.full(len(uv), PALM, np.uint8)
        rest = ~ctx.palm
        stats = self._gaussians(ref, FINGER_LABELS)
        if not stats or not rest.any():
            return lab, {}
        classes = np.array(sorted(stats))
        score = np.empty((rest.sum(), len(classes)))
        exemplars = {}
        v, u = det.pixels[rest].T
        dz_ok = np.abs(det.depth_mm[v, u] - ref.depth_mm[v, u]) < cfg.exemplar_depth_mm
        ref_lab = ref.labels[v, u]
        uv_rest = uv[rest]
        chosen = []                                   # (class column, exemplar row)
        for k, c in enumerate(classes):
            prior, mean, cov = stats[c]
            score[:, k] = np.log(prior) + self._log_gauss(uv_rest, mean, cov)      # eq. (5)
            if use_df and ctx.signs.shape[1]:
                # exemplar: spiral search from the class's centre of gravity for the nearest
                # pixel whose depth agrees with the reference
                r = np.hypot(uv_rest[:, 0] - mean[0], uv_rest[:, 1] - mean[1])
                cand = np.flatnonzero(dz_ok & (r < cfg.exemplar_radius_px) &
                                      ((ref_lab == c) | (not cfg.exemplar_same_label)))
                if cand.size:
                    e = int(cand[np.argmin(r[cand])])
                    exemplars[int(c)] = int(np.flatnonzero(rest)[e])
                    chosen.append((k, e))
        if chosen:
            # eq. (4) for all exemplars at once. With P = [d > 0] and N = [d < 0],
            # |d_p - d_q| = (P_p xor P_q) + (N_p xor N_q), a sum of matrix products.
            s = ctx.signs[rest]
            P, N = (s > 0).astype(np.float32), (s < 0).astype(np.float32)
            cols, rows = zip(*chosen)
            Pe, Ne = P[list(rows)].T, N[list(rows)].T                 # (M, n_exemplars)
            dist_f = (P.sum(1) + N.sum(1))[:, None] + (Pe.sum(0) + Ne.sum(0))[None] \
                - 2.0 * (P @ Pe + N @ Ne)
            score[:, list(cols)] += -cfg.df_lambda * dist_f                        # eq. (6)
        lab[rest] = classes[np.argmax(score, axis=1)]
        return lab, exemplars

    def _classify_ours(self, ctx: ParseContext, uv: np.ndarray) -> np.ndarray:
        """Eq. (5) without D_F, plus the 3D distance of each pixel to each part's surface.

        The aligned reference renders each part where the model is; a pixel far (in 3D) from
        every visible point of a part is unlikely to belong to it. This separates fingers that
        touch side by side or cross in the image, where 2D position alone is ambiguous. The
        palm pixels that fail the paper's criteria compete with the fingers here too.
        """
        cfg, det, ref = self.cfg, ctx.det, ctx.reference
        lab = np.full(len(uv), PALM, np.uint8)
        rest = ~ctx.palm
        classes = np.array([PALM, *FINGER_LABELS])
        rv, ru = ref.pixels.T                                 # the labelled pixels, row-major
        stats = self._gaussians(ref, classes, (rv, ru))
        if not stats or not rest.any():
            return lab
        # the reference points grouped by part (row-major within each): part c is a slice
        ref_lab = ref.labels[rv, ru]
        order = np.argsort(ref_lab, kind="stable")
        ref_pts = ref.points[order]
        bounds = np.searchsorted(ref_lab[order], np.arange(9))
        present = np.array(sorted(stats))
        d_max = 4.0 * cfg.nn_sigma_m
        pts = det.points[rest]
        uv_rest = uv[rest]
        prior, mean, cov = (np.array([stats[c][i] for c in present]) for i in range(3))
        gauss = np.log(prior) + self._log_gauss(uv_rest, mean, cov)      # eq. (5) alone, (N, parts)
        # The distance term lies in [-pen, 0]. Each pixel's distance to its best part by eq. (5)
        # alone is measured first; a part whose eq. (5) score cannot beat that pixel's score so
        # far never wins, and its distance is not needed (the argmax is the same).
        pen = 0.5 * (d_max / cfg.nn_sigma_m) ** 2
        score = gauss - pen
        trees = {}

        def measure(k, sel):             # score of part k at pixels ``sel`` with its distance
            c = present[k]
            if c not in trees:
                part_pts = ref_pts[bounds[c]:bounds[c + 1]]
                trees[c] = (np.minimum.reduce(part_pts, 0) - d_max, np.maximum.reduce(part_pts, 0) + d_max,
                            cKDTree(part_pts, balanced_tree=False, compact_nodes=False))
            lo, hi, tree = trees[c]
            # only points within d_max of the part's bounding box can be nearer than d_max
            p = pts[sel]
            near = (p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1]) & \
                (p[:, 2] >= lo[2]) & (p[:, 2] <= hi[2])
            sel = sel[near]
            if sel.size:
                dist = np.minimum(tree.query(p[near], distance_upper_bound=d_max)[0], d_max)
                score[sel, k] = gauss[sel, k] - 0.5 * (dist / cfg.nn_sigma_m) ** 2
            return sel

        first = np.argmax(gauss, axis=1)
        for k in range(len(present)):
            measure(k, np.flatnonzero(first == k))
        best = score[np.arange(len(pts)), first]
        for k in range(len(present)):
            measure(k, np.flatnonzero((first != k) & (gauss[:, k] > best)))
        lab[rest] = present[np.argmax(score, axis=1)]
        return lab

    def parse(self, det: Detection, ref_pose: Pose, mode: str = "paper") -> Parsing:
        """Detect-to-labels in one call (see :meth:`prepare` and :meth:`classify`)."""
        return self.classify(self.prepare(det, ref_pose), mode)


def labeling_accuracy(pred: np.ndarray, truth: np.ndarray, depth_mm: np.ndarray) -> float:
    """Share of true hand pixels (palm and fingers) with a reading that got the right label.

    A pixel left out of the detected hand (label 0) counts as wrong.
    """
    hand = (truth >= 1) & (truth <= 6) & (depth_mm > 0)
    if not hand.any():
        return float("nan")
    return float((pred[hand] == truth[hand]).mean())
