"""Hand detection in a depth frame (paper section 5): foreground, palm circle, forearm cut.

The paper assumes the hand is the nearest object. Real frames also hold isolated near outliers,
a body within the band z0 + c, or an arm that joins the body, so the foreground of eq. (2) is
split into objects at depth steps, specks are rejected by their metric area, and the palm is
searched only near the hand's own depth. The palm is the largest inscribed circle of the
foreground (a distance transform), its centre tracked by a Kalman filter so that each frame
searches near the prediction first; the forearm is cut by the circle's tangent line
perpendicular to the forearm direction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .camera import Intrinsics, backproject
from .config import DetectConfig

_SHIFTS = ((0, 1), (1, 0), (1, 1), (1, -1))  # half of the 8-neighbourhood


@dataclass
class Detection:
    """Result of :meth:`HandDetector.detect`; ``found`` False means no hand (``reason`` says why)."""

    found: bool
    reason: str = ""
    z0_mm: float = 0.0
    palm_px: np.ndarray = field(default_factory=lambda: np.zeros(2))     # (u, v)
    palm_radius_px: float = 0.0
    palm_radius_m: float = 0.0
    palm_surface: np.ndarray = field(default_factory=lambda: np.zeros(3))  # skin under C_p
    palm_center: np.ndarray = field(default_factory=lambda: np.zeros(3))   # T_g, model centre
    forearm_dir: np.ndarray | None = None   # unit (du, dv) from the palm toward the forearm
    mask: np.ndarray | None = None          # U_H, (H, W) bool
    depth_mm: np.ndarray | None = None      # F_D, 0 outside U_H
    points: np.ndarray | None = None        # F_V, (N, 3)
    pixels: np.ndarray | None = None        # (N, 2) (row, column) of F_V
    object_mask: np.ndarray | None = None   # the whole object the hand belongs to (with forearm)
    searched_locally: bool = False


def depth_steps(depth_mm: np.ndarray, valid: np.ndarray, jump_mm: float) -> np.ndarray:
    """Pixels with an 8-neighbour reading more than ``jump_mm`` nearer or farther."""
    d = depth_mm
    step = np.zeros(d.shape, bool)
    h, w = d.shape
    for dv, du in _SHIFTS:
        a = (slice(0, h - dv), slice(max(0, -du), w - max(0, du)))
        b = (slice(dv, h), slice(max(0, du), w - max(0, -du)))
        s = valid[a] & valid[b] & (np.abs(d[a] - d[b]) > jump_mm)
        step[a] |= s
        step[b] |= s
    return step


def _nonzero(m: np.ndarray):
    """np.nonzero of a 2D array (rows, columns in row-major order), about 2.5 times quicker."""
    return np.divmod(np.flatnonzero(m), m.shape[1])


def _percentile(x: np.ndarray, q: float) -> float:
    """np.percentile of a 1D array without NaNs (linear interpolation), the same value by
    np.partition (np.percentile costs ~0.1 ms a call)."""
    i = q / 100.0 * (len(x) - 1)
    lo = int(np.floor(i))
    hi = min(lo + 1, len(x) - 1)
    p = np.partition(x, (lo, hi))
    return float(p[lo] + (i - lo) * (float(p[hi]) - float(p[lo])))


def pixel_area_m2(depth_mm: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Metric area each pixel covers at its depth."""
    z = depth_mm * 1e-3
    return z * z / (K.fx * K.fy)


class HandDetector:
    """Per-frame hand detector with a Kalman-tracked palm centre.

    Parameters
    ----------
    intrinsics : Intrinsics
    config : DetectConfig
    scale : float
        Hand size factor (the model's); scales the palm and hand radii.
    """

    def __init__(self, intrinsics: Intrinsics, config: DetectConfig = DetectConfig(),
                 scale: float = 1.0):
        self.K = intrinsics
        self.cfg = config
        self.scale = scale
        k = 2 * max(1, round(intrinsics.width / 320)) + 1
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self.reset()

    def reset(self) -> None:
        """Forget the tracked palm (the next frame searches the whole image)."""
        self._kf = None
        self._last_radius = 0.0
        self._last_depth = 0.0

    # ---- Kalman filter on the palm centre (u, v, du, dv), constant velocity
    def _kalman_predict(self) -> np.ndarray | None:
        if self._kf is None:
            return None
        return self._kf.predict()[:2, 0].copy()

    def _kalman_correct(self, uv: np.ndarray) -> None:
        if self._kf is None:
            kf = cv2.KalmanFilter(4, 2)
            kf.transitionMatrix = np.array([[1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]],
                                           np.float32)
            kf.measurementMatrix = np.eye(2, 4, dtype=np.float32)
            kf.processNoiseCov = np.eye(4, dtype=np.float32) * self.cfg.kalman_process_px ** 2
            kf.measurementNoiseCov = np.eye(2, dtype=np.float32) * self.cfg.kalman_measure_px ** 2
            kf.errorCovPost = np.eye(4, dtype=np.float32) * 100.0
            kf.statePost = np.array([[uv[0]], [uv[1]], [0], [0]], np.float32)
            self._kf = kf
        else:
            self._kf.correct(np.asarray(uv, np.float32).reshape(2, 1))

    # ---- detection
    def detect(self, depth_mm: np.ndarray) -> Detection:
        """Find the hand in one depth frame (mm, 0 = no reading). Never raises on bad content."""
        K = self.K
        d = np.nan_to_num(np.asarray(depth_mm, dtype=np.float32), nan=0.0, posinf=0.0)
        if d.shape != (K.height, K.width):
            raise ValueError(f"depth frame is {d.shape[1]} x {d.shape[0]}, the camera is "
                             f"{K.width} x {K.height}")
        prediction = self._kalman_predict()
        det = Detection(False)
        if prediction is not None and self._last_depth > 0:
            # search locally first: a window around the predicted palm, a hand's reach wide
            det = self._detect_window(d, prediction)
        if not det.found:
            det = self._detect(d, prediction)
        if det.found:
            self._kalman_correct(det.palm_px)
            self._last_radius = det.palm_radius_px
            self._last_depth = float(-det.palm_surface[2] * 1e3)
        else:
            self.reset()
        return det

    def _detect_window(self, d: np.ndarray, prediction: np.ndarray) -> Detection:
        """:meth:`_detect` inside a window around ``prediction``, in full-frame coordinates."""
        K, H, W = self.K, d.shape[0], d.shape[1]
        r = int(self.cfg.window_reach * self.cfg.hand_radius_m * self.scale * K.fx /
                (self._last_depth * 1e-3))
        u, v = int(round(prediction[0])), int(round(prediction[1]))
        box = (slice(max(0, v - r), min(H, v + r + 1)), slice(max(0, u - r), min(W, u + r + 1)))
        oy, ox = box[0].start, box[1].start
        if box[0].stop - oy < 8 or box[1].stop - ox < 8:
            return Detection(False, "prediction outside the image")
        self.K = Intrinsics(K.fx, K.fy, K.cx - ox, K.cy - oy, box[1].stop - ox, box[0].stop - oy)
        try:
            det = self._detect(np.ascontiguousarray(d[box]), prediction - [ox, oy])
        finally:
            self.K = K
        if not det.found:
            return det
        # a hand cut by the window (not by the image) is only partly seen: search the frame
        m = det.mask
        edges = [(m[0], oy > 0), (m[-1], box[0].stop < H), (m[:, 0], ox > 0), (m[:, -1], box[1].stop < W)]
        if any(inner and line.any() for line, inner in edges):
            return Detection(False, "hand leaves the search window")
        for name in ("mask", "depth_mm", "object_mask"):
            full = np.zeros((H, W), getattr(det, name).dtype)
            full[box] = getattr(det, name)
            setattr(det, name, full)
        det.palm_px = det.palm_px + [ox, oy]
        det.pixels = det.pixels + [oy, ox]
        return det

    def _objects(self, d: np.ndarray, valid: np.ndarray) -> tuple[list, float, str, np.ndarray]:
        """Objects in the foreground band of eq. (2), nearest first, specks rejected.

        Each object is ``(box, mask)``: a bounding box (two slices) and its mask inside it.
        Also returns z0, the reason when there is none, and the depth-step mask.

        z0 is the nearest reading of an object of at least ``min_area_m2``, so a few noisy near
        pixels cannot move the band; objects are split where the depth steps by ``jump_mm``.
        """
        cfg = self.cfg
        step = depth_steps(d, valid, cfg.jump_mm)
        area = pixel_area_m2(d, self.K)
        # a reading in no flat patch (all its neighbours step away) is a speck: not a z0
        flat = valid & ~step
        avail = valid.copy()
        for _ in range(12):
            if not flat.any():
                break
            z0 = float(d[flat].min())
            band = avail & (d < z0 + cfg.band_m * 1e3)                       # eq. (2)
            n, lab, stats, _ = cv2.connectedComponentsWithStats((band & ~step).astype(np.uint8),
                                                                connectivity=8)
            areas = np.bincount(lab.ravel(), weights=area.ravel(), minlength=n)
            areas[0] = 0.0
            is_big = areas >= cfg.min_area_m2 * self.scale ** 2
            big = np.flatnonzero(is_big)
            seeds = band & (d < z0 + cfg.jump_mm)
            if not is_big[lab[seeds]].any():            # the nearest readings are specks
                gone = (np.isin(lab, np.unique(lab[seeds])) & (lab > 0)) | seeds
                avail &= ~gone
                flat &= ~gone
                continue
            h, w = d.shape
            found = []
            for k in big:
                x, y, bw, bh = stats[k, :4]
                box = (slice(max(0, y - 2), min(h, y + bh + 2)), slice(max(0, x - 2), min(w, x + bw + 2)))
                found.append((float(d[box][lab[box] == k].min()), k, box))
            objects = [(box, lab[box] == k) for _, k, box in sorted(found)[:cfg.max_candidates]]
            return objects, z0, "", step
        return [], 0.0, "no object large enough to be a hand (only specks)", step

    def _palm(self, d_full: np.ndarray, box, obj: np.ndarray, prediction: np.ndarray | None) -> dict:
        """Largest inscribed circle of the object's part near the hand, and hand-likeness.

        Works inside the object's box; pixel coordinates returned are of the full image.
        """
        cfg = self.cfg
        oy, ox = box[0].start, box[1].start
        K = self.K
        K = Intrinsics(K.fx, K.fy, K.cx - ox, K.cy - oy, obj.shape[1], obj.shape[0])
        d = d_full[box]
        if prediction is not None:
            prediction = np.asarray(prediction) - [ox, oy]
        z0 = float(d[obj].min())
        # where to look: near the predicted palm when tracking, else near the object's nearest
        # readings (the paper's "hand is the nearest object"); within palm_band in depth and a
        # hand's reach in 3D of that anchor
        anchor_z = z0
        if prediction is not None and self._last_depth > 0:
            anchor_z = max(z0, self._last_depth - 0.5 * cfg.palm_band_m * 1e3)
            su, sv = np.array([prediction[0]]), np.array([prediction[1]])
            seed = backproject(su, sv, np.array([self._last_depth * 1e-3]), K)
        else:
            sv, su = _nonzero(obj & (d < z0 + cfg.jump_mm))
            seed = self._near_seeds(backproject(su, sv, d[sv, su] * 1e-3, K), d[sv, su])
        near = obj & (d < anchor_z + cfg.palm_band_m * 1e3)
        # pixels without a reading (dropouts along the hand's own depth steps) are filled when
        # the hand surrounds them; real gaps (between fingers) hold readings and stay open
        closed = cv2.morphologyEx(near.astype(np.uint8), cv2.MORPH_CLOSE, self._kernel) > 0
        near = near | (closed & ~(d > 0))
        n_holes, holes, hstats, _ = cv2.connectedComponentsWithStats((~near).astype(np.uint8), connectivity=4)
        hx, hy, hw, hh, ha = hstats.T
        enclosed = (hx > 0) & (hy > 0) & (hx + hw < near.shape[1]) & (hy + hh < near.shape[0]) & \
            (ha < cfg.max_hole * near.sum())
        enclosed[0] = False
        near_u8 = (near | enclosed[holes]).astype(np.uint8)
        # zero border: a palm must fit inside the image (a body cut by the frame edge is no palm)
        dt_all = cv2.distanceTransform(np.pad(near_u8, 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
        nv, nu = _nonzero(near_u8)
        dz = np.where(d[nv, nu] > 0, d[nv, nu], anchor_z) * 1e-3
        pts = backproject(nu, nv, dz, K)
        reach = np.zeros(len(pts), bool)
        for c in seed:
            reach |= np.linalg.norm(pts - c, axis=1) < cfg.hand_radius_m * self.scale
        dt = np.zeros_like(dt_all)
        dt[nv[reach], nu[reach]] = dt_all[nv[reach], nu[reach]]
        dt[~(obj & (d > 0))] = 0.0          # the centre itself must be a reading of the object
        out = {"z0": z0, "dt": dt_all, "near": near_u8, "ok": False, "fingers": 0.0,
               "r_m": 0.0, "z": 0.0, "local": False, "pu": ox, "pv": oy, "r_px": 0.0}
        dt_max = dt.max()
        if dt_max < 1.0:
            out["why"] = "no blob wide enough for a palm"
            return out
        # thin parts (fingers): the widest inscribed circle in the neighbourhood is narrow
        k = max(3, int(dt_max) | 1)
        local_width = cv2.dilate(dt_all, np.ones((k, k), np.uint8))   # square: separable, fast
        tv, tu = _nonzero(near_u8 & (local_width < cfg.finger_width * dt_max))
        # palm candidates: the global maximum, the maximum near the Kalman prediction, and the
        # other peaks nearly as wide; the palm is the one with most fingers around it (the
        # forearm can be as wide as a fist), the tracked one preferred
        peaks = {np.unravel_index(int(np.argmax(dt)), dt.shape): 0.0}
        tracking = prediction is not None and self._last_radius > 0
        if tracking:
            r = cfg.local_radius * self._last_radius
            u0, v0 = prediction
            vs = slice(max(0, int(v0 - r)), max(0, int(v0 + r) + 1))
            us = slice(max(0, int(u0 - r)), max(0, int(u0 + r) + 1))
            win = dt[vs, us]
            if win.size and win.max() * cfg.local_ratio >= dt_max:
                lv, lu = np.unravel_index(int(np.argmax(win)), win.shape)
                peaks[(lv + vs.start, lu + us.start)] = cfg.tracked_bonus
        is_peak = (dt >= cv2.dilate(dt, np.ones((k, k), np.uint8))) & (dt > cfg.peak_ratio * dt_max)
        for p in zip(*_nonzero(is_peak)):
            peaks.setdefault(p, 0.0)
        # finger pixels in the ring of 1.1 to 4 radii around each candidate, all at once
        pk = np.array(list(peaks))                                          # (P, 2) (v, u)
        r_pk = dt[pk[:, 0], pk[:, 1]].astype(float)[:, None]
        dist_all = np.hypot(tu[None] - pk[:, 1:], tv[None] - pk[:, :1])     # (P, T)
        ring_all = (dist_all > 1.1 * r_pk) & (dist_all < 4.0 * r_pk)
        fingers_all = ring_all.sum(1) / (np.pi * r_pk[:, 0] ** 2)
        tracked = any(b > 0 for b in peaks.values())
        best, best_score = None, -1.0
        for i, ((pv, pu), bonus) in enumerate(peaks.items()):
            if tracked and bonus == 0 and \
                    abs(np.log(r_pk[i, 0] / self._last_radius)) > np.log(1 + cfg.radius_change):
                continue     # while tracking, a palm does not change its size from frame to frame
            fingers = fingers_all[i]
            score = min(fingers, 1.0) + bonus
            if score > best_score:
                best, best_score, best_fingers, local, best_i = (pv, pu), score, fingers, bonus > 0, i
        pv, pu = best
        ring, dist = ring_all[best_i], dist_all[best_i]
        finger_dir = np.stack([tu[ring] - pu, tv[ring] - pv], 1) / np.maximum(dist[ring, None], 1e-9)
        r_px = float(dt[pv, pu])
        out.update(pu=pu + ox, pv=pv + oy, r_px=r_px, local=local, fingers=float(best_fingers),
                   finger_dir=finger_dir.mean(0) if len(finger_dir) else np.zeros(2))
        # the palm is the farthest surface in its circle: fingers curled in front of it are not
        # (the percentile over the disk, cut to the disk's own box)
        rr = max(1, int(round(r_px)))
        cu, cv_ = int(round(pu)), int(round(pv))
        sub = (slice(max(0, cv_ - rr), cv_ + rr + 1), slice(max(0, cu - rr), cu + rr + 1))
        disk = self._disk(d[sub].shape, cu - sub[1].start, cv_ - sub[0].start, rr) & obj[sub] & (d[sub] > 0)
        z = _percentile(d[sub][disk], cfg.palm_depth_percentile) if disk.any() else float(d[pv, pu])
        r_m = r_px * z * 1e-3 / K.fx
        lo, hi = (x * self.scale for x in cfg.palm_radius_m)
        if tracking:
            lo = cfg.tracked_palm_radius_min_m * self.scale    # a tracked palm turned edge-on
        out.update(z=z, r_m=r_m)
        if not lo <= r_m <= hi:
            size = "small (too far, or not a hand)" if r_m < lo else "large (not a hand)"
            out["why"] = f"palm circle too {size}: radius {r_m * 1e3:.0f} mm"
            return out
        out.update(ok=True, why="")
        return out

    def _near_seeds(self, points: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
        """Centres of the clusters of an object's nearest readings, nearest cluster first.

        An arm held upright far from the camera has its hand and its forearm's end about as
        near: the mean of all near readings falls on the forearm, a hand's reach from the palm.
        Each cluster gathers the readings within a hand's reach of the nearest one left.
        """
        reach = self.cfg.hand_radius_m * self.scale
        left = np.argsort(depth_mm, kind="stable")
        seeds = []
        while len(left) and len(seeds) < self.cfg.near_clusters:
            p = points[left]
            member = np.linalg.norm(p - p[0], axis=1) < reach
            seeds.append(p[member].mean(0))
            left = left[~member]
        return np.array(seeds)

    def _candidates(self, d: np.ndarray, prediction: np.ndarray | None):
        """The frame's objects (nearest first), their palms, z0, and the index of the hand
        (None, with the reason, when there is none)."""
        cfg = self.cfg
        valid = (d > 0) & (d < cfg.max_depth_m * 1e3)
        if valid.sum() < 20:
            return [], [], 0.0, None, "no depth readings within range"
        objects, z0, why, step = self._objects(d, valid)
        if not objects:
            return [], [], 0.0, None, why
        # the hand: the object holding the predicted palm, else the nearest hand-like object,
        # else the nearest object with a plausible palm
        objects = [self._grow(d, valid, step, c) for c in objects]
        palms = [self._palm(d, box, obj, prediction) for box, obj in objects]
        choice = self._choose(objects, palms, prediction)
        return objects, palms, z0, choice, "" if choice is not None else palms[0]["why"]

    def _detect(self, d: np.ndarray, prediction: np.ndarray | None) -> Detection:
        objects, palms, z0, choice, why = self._candidates(d, prediction)
        if choice is None:
            return Detection(False, why, z0_mm=z0)
        return self._region(d, objects[choice], palms[choice], z0)

    def alternatives(self, depth_mm: np.ndarray, chosen: Detection, count: int = 2) -> list[Detection]:
        """Other objects of the frame with a plausible palm, most hand-like first, searched in
        the whole frame without the Kalman prediction: the hand, when ``chosen`` (this frame's
        detection) is not it (a body nearer than the hand). For a start, which tries each
        (the model's fit decides); the Kalman state is left as it is (:meth:`accept` takes
        one)."""
        d = np.nan_to_num(np.asarray(depth_mm, dtype=np.float32), nan=0.0, posinf=0.0)
        objects, palms, z0, choice, _ = self._candidates(d, None)
        order = sorted((i for i, p in enumerate(palms) if p["ok"]), key=lambda i: -palms[i]["fingers"])
        if choice is not None:
            order.remove(choice)
            order.insert(0, choice)
        out = []
        for i in order:
            if len(out) >= count:
                break
            c = self._region(d, objects[i], palms[i], z0)
            if c.found and np.hypot(*(c.palm_px - chosen.palm_px)) > 2 * chosen.palm_radius_px:
                out.append(c)
        return out

    def accept(self, det: Detection) -> None:
        """Track from ``det`` (a start chose it among :meth:`alternatives`)."""
        self.reset()
        self._kalman_correct(det.palm_px)
        self._last_radius = det.palm_radius_px
        self._last_depth = float(-det.palm_surface[2] * 1e3)

    def _region(self, d: np.ndarray, candidate, P: dict, z0: float) -> Detection:
        """The hand region U_H, the forearm's direction and the palm of one candidate object."""
        cfg, K = self.cfg, self.K
        box, obj = candidate
        oy, ox = box[0].start, box[1].start
        near_b, dt_b = P["near"], P["dt"]
        db = d[box]
        Kb = Intrinsics(K.fx, K.fy, K.cx - ox, K.cy - oy, obj.shape[1], obj.shape[0])
        r_px, z_palm = P["r_px"], P["z"]
        pu, pv = P["pu"] - ox, P["pv"] - oy
        # forearm direction: the thick part joined to the palm circle beyond it (fingers are
        # thin, so only the wrist and forearm connect to the palm through thick pixels)
        thick = (near_b > 0) & (dt_b > cfg.forearm_thickness * r_px)
        _, tl = cv2.connectedComponents(thick.astype(np.uint8), connectivity=8)
        vv, uu = _nonzero((tl == tl[pv, pu]) & (tl > 0))
        off = np.stack([uu - pu, vv - pv], 1).astype(np.float64)
        dist = np.linalg.norm(off, axis=1)
        out = (dist > 1.4 * r_px) & (dist < 3.5 * r_px)
        forearm = None
        if out.sum() >= 3:
            mean = (off[out] / dist[out, None]).mean(0)
            if np.linalg.norm(mean) > 0.3:
                forearm = mean / np.linalg.norm(mean)
        # the forearm is never on the fingers' side; when the fingers point one clear way and
        # no forearm was seen (or it was seen on their side), cut opposite the fingers
        fd = P["finger_dir"]
        if np.linalg.norm(fd) > cfg.finger_dir_strength:
            fd = fd / np.linalg.norm(fd)
            if forearm is None or forearm @ fd > 0:
                forearm = -fd
        # hand region U_H: before the cut line, within a hand's reach of the palm, connected
        palm_surface = backproject(pu, pv, z_palm * 1e-3, Kb)
        hv, hu = _nonzero(obj)
        keep = np.ones(hv.size, bool)
        if forearm is not None:
            proj = (hu - pu) * forearm[0] + (hv - pv) * forearm[1]
            keep &= proj < r_px * (1.0 + cfg.cut_offset)
        pts = backproject(hu, hv, db[hv, hu] * 1e-3, Kb)
        keep &= np.linalg.norm(pts - palm_surface, axis=1) < cfg.hand_radius_m * self.scale
        region = np.zeros(obj.shape, np.uint8)
        region[hv[keep], hu[keep]] = 1
        # connected through gaps of a pixel or two (no-reading seams along the hand's own steps)
        _, lab = cv2.connectedComponents(cv2.dilate(region, np.ones((3, 3), np.uint8)), connectivity=8)
        if lab[pv, pu] == 0:
            return Detection(False, "palm centre fell outside the hand region", z0_mm=z0)
        inside = (lab[hv, hu] == lab[pv, pu])
        v, u = hv[inside] + oy, hu[inside] + ox
        mask = np.zeros(d.shape, bool)
        mask[v, u] = True
        object_mask = np.zeros(d.shape, bool)
        object_mask[box] = obj
        depth_hand = np.where(mask, d, 0.0).astype(np.float32)
        center = backproject(pu + ox, pv + oy, z_palm * 1e-3 + cfg.palm_half_thickness_m * self.scale, K)
        return Detection(True, "", z0_mm=z0, palm_px=np.array([float(pu + ox), float(pv + oy)]),
                         palm_radius_px=r_px, palm_radius_m=P["r_m"],
                         palm_surface=backproject(pu + ox, pv + oy, z_palm * 1e-3, K),
                         palm_center=center, forearm_dir=forearm, mask=mask,
                         depth_mm=depth_hand, points=pts[inside], pixels=np.stack([v, u], 1),
                         object_mask=object_mask, searched_locally=P["local"])

    def _grow(self, d: np.ndarray, valid: np.ndarray, step_full: np.ndarray, candidate):
        """A candidate's whole object: its step-split component, plus the parts split off by
        depth steps that lie within the palm band (curled fingers in front of the palm), plus
        the step pixels on its side. A body behind the hand is beyond the band and stays out.
        """
        cfg, K = self.cfg, self.K
        h, w = d.shape
        cbox, cobj = candidate
        z0 = float(d[cbox][cobj].min())
        m = int(cfg.hand_radius_m * self.scale * K.fx / (z0 * 1e-3) / 2)
        box = (slice(max(0, cbox[0].start - m), min(h, cbox[0].stop + m)),
               slice(max(0, cbox[1].start - m), min(w, cbox[1].stop + m)))
        oy, ox = box[0].start, box[1].start
        obj = np.zeros((box[0].stop - oy, box[1].stop - ox), bool)
        obj[cbox[0].start - oy:cbox[0].stop - oy, cbox[1].start - ox:cbox[1].stop - ox] = cobj
        db, step, vb = d[box], step_full[box], valid[box]
        parts = vb & ~step & ~obj
        front = parts & (db < z0 + cfg.palm_band_m * 1e3)
        if front.any():
            # the parts are split by depth steps alone and judged whole: one no larger than a
            # hand is a curled finger or the palm behind them, and its readings within the
            # band are joined; a larger one is a surface behind the hand (a wall, a table, a
            # body a hand's width away), which the band's edge would otherwise cut into specks
            n, lab = cv2.connectedComponents(parts.astype(np.uint8), connectivity=8)
            area = np.bincount(lab.ravel(), weights=pixel_area_m2(db, K).ravel(), minlength=n)
            ok = area <= cfg.max_part_m2 * self.scale ** 2
            ok[0] = False
            front &= ok[lab]
            lab[~front] = 0
            for _ in range(3):
                near = cv2.dilate(obj.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
                touch = np.unique(lab[near & front])
                touch = touch[touch > 0]
                if not touch.size:
                    break
                joined = np.isin(lab, touch)
                obj |= joined
                front &= ~joined
        # give back the step pixels on the object's side of a depth step: those with an
        # object neighbour at about their depth
        hh, ww = obj.shape
        for _ in range(2):      # steep sides make step bands two pixels wide
            ring = step & vb & (cv2.dilate(obj.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0) & ~obj
            if not ring.any():
                break
            pad = np.pad(np.where(obj, db, np.inf).astype(np.float32), 1, constant_values=np.inf)
            close = np.zeros(obj.shape, bool)
            for dv in (-1, 0, 1):
                for du in (-1, 0, 1):
                    close |= np.abs(pad[1 + dv:1 + dv + hh, 1 + du:1 + du + ww] - db) < cfg.jump_mm
            obj |= ring & close
        return box, obj

    def _choose(self, objects, palms, prediction) -> int | None:
        """The hand: the object holding the predicted palm; else, among objects nearly as near
        as the nearest plausible one, the most hand-like; else the nearest plausible one."""
        ok = [i for i, p in enumerate(palms) if p["ok"]]
        if not ok:
            return None
        if prediction is not None:
            u, v = np.round(prediction).astype(int)
            for i in ok:
                box, obj = objects[i]
                y, x = v - box[0].start, u - box[1].start
                if 0 <= y < obj.shape[0] and 0 <= x < obj.shape[1] and obj[y, x]:
                    return i
        # the paper's "the hand is the nearest object", if it is hand-like; else the most
        # hand-like of those nearly as near (a noisy body edge can look as fingered as a hand,
        # so a farther rival never beats a hand-like nearest object)
        if palms[ok[0]]["fingers"] >= self.cfg.min_fingers:
            return ok[0]
        z_first = palms[ok[0]]["z0"]
        close = [i for i in ok if palms[i]["z0"] < z_first + self.cfg.rival_depth_mm]
        best = max(close, key=lambda i: palms[i]["fingers"])
        return best if palms[best]["fingers"] >= self.cfg.min_fingers else ok[0]

    @staticmethod
    def _disk(shape, u: float, v: float, r: float) -> np.ndarray:
        m = np.zeros(shape, np.uint8)
        cv2.circle(m, (int(round(u)), int(round(v))), max(1, int(round(r))), 1, -1)
        return m > 0


def detect(depth_mm: np.ndarray, intrinsics: Intrinsics, config: DetectConfig = DetectConfig(),
           scale: float = 1.0) -> Detection:
    """Detect the hand in a single frame without tracking (see :class:`HandDetector`)."""
    return HandDetector(intrinsics, config, scale).detect(depth_mm)
