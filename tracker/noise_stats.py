"""Statistics of a depth camera's holes, edges and noise around a hand, real or synthetic.

The same measurements run on the real SR305 frames and on synthetic ones, so a noise model
(:mod:`tracker.noise`) can be matched to the camera (``scripts/measure_noise.py``):

* the hand: the readings flood-filled from the palm centre's pixel (neighbours within
  ``step_mm``), within ``reach_m`` in 3D of the palm centre. The *arm* is the same fill
  without the reach limit; readings outside it are background (a body, a wall);
* edge gaps: for each hand pixel on the hand's boundary, the distance (px) to the nearest
  background reading at least ``jump_mm`` behind it, when within ``max_gap_px``: the width of
  the band without reading between hand and background. Sides are named by the direction to
  that reading (right = +u). A projector's shadow widens one side; the geometric shadow is
  fx b (1/z_hand - 1/z_background) px for a baseline b (:func:`tracker.noise.projector_shadow`),
  so ``(gap - e) / (fx (1/z_h - 1/z_b))``, with e the other sides' gap, estimates b;
* interior holes: the share of pixels without reading inside the hand's filled silhouette
  eroded by 3 px, and the number of such hole blobs per 10 000 interior pixels;
* palm noise: the residual (unbiased standard deviation, mm) of plane fits in w x w windows
  lying wholly on the palm (a disc of ``palm_radius_m`` around the palm centre), median over
  windows. Smooth noise and the palm's curvature both grow with w.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from .camera import Intrinsics, backproject

SIDES = ("right", "left", "down", "up")
WINDOWS = (3, 5, 9)


@dataclass(frozen=True)
class StatsConfig:
    step_mm: float = 12.0
    band_mm: float = 100.0
    reach_m: float = 0.2
    jump_mm: float = 60.0
    max_gap_px: float = 30.0
    palm_radius_m: float = 0.022
    interior_erosion_px: int = 3


def hand_regions(depth_mm: np.ndarray, K: Intrinsics, palm_px, cfg: StatsConfig = StatsConfig()):
    """(hand mask, arm mask, palm depth mm) grown from the palm centre's pixel ``palm_px``."""
    d = np.asarray(depth_mm, np.float64)
    H, W = d.shape
    valid = d > 0
    u, v = int(round(palm_px[0])), int(round(palm_px[1]))
    win = d[max(v - 3, 0):v + 4, max(u - 3, 0):u + 4]
    if not (win > 0).any():
        raise ValueError(f"no depth reading near the palm centre pixel ({u}, {v})")
    z0 = float(np.median(win[win > 0]))
    ys, xs = np.nonzero(valid & (np.abs(d - z0) < cfg.step_mm))
    k = int(np.argmin((ys - v) ** 2 + (xs - u) ** 2))
    mask = np.ones((H + 2, W + 2), np.uint8)
    mask[1:-1, 1:-1] = ~valid
    cv2.floodFill(d.astype(np.float32), mask, (int(xs[k]), int(ys[k])), 0, cfg.step_mm, cfg.step_mm,
                  4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))
    arm = mask[1:-1, 1:-1] == 255
    vv, uu = np.mgrid[0:H, 0:W]
    P = backproject(uu, vv, d * 1e-3, K)
    c = backproject(u, v, z0 * 1e-3, K)
    hand = arm & (np.abs(d - z0) < cfg.band_mm) & (np.linalg.norm(P - c, axis=-1) < cfg.reach_m)
    return hand, arm, z0


def edge_gaps(depth_mm: np.ndarray, hand: np.ndarray, arm: np.ndarray,
              cfg: StatsConfig = StatsConfig()) -> dict:
    """Gap (px), side index (SIDES), hand and background depth (mm) of each boundary pixel."""
    d = np.asarray(depth_mm, np.float64)
    valid = d > 0
    bg = valid & ~arm
    if not bg.any():
        e = np.empty(0)
        return {"gap": e, "side": e.astype(int), "z_hand": e, "z_bg": e}
    dist, (iv, iu) = ndimage.distance_transform_edt(~bg, return_indices=True)
    no_reading_near = cv2.dilate((~valid).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    inner = cv2.erode(hand.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
    v, u = np.nonzero(hand & ~inner & no_reading_near & (dist <= cfg.max_gap_px + 1))
    zh, zb = d[v, u], d[iv[v, u], iu[v, u]]
    ok = zb - zh > cfg.jump_mm
    v, u, zh, zb = v[ok], u[ok], zh[ok], zb[ok]
    dv, du = iv[v, u] - v, iu[v, u] - u
    # within 26.6 deg (a slope of 1/2) of an axis; diagonal directions are left out (-1)
    side = np.where(np.abs(dv) * 2 <= np.abs(du), np.where(du > 0, 0, 1),
                    np.where(np.abs(du) * 2 <= np.abs(dv), np.where(dv > 0, 2, 3), -1))
    return {"gap": dist[v, u] - 1.0, "side": side, "z_hand": zh, "z_bg": zb}


def interior_holes(depth_mm: np.ndarray, hand: np.ndarray, cfg: StatsConfig = StatsConfig()):
    """(pixels without reading, interior pixels, hole blobs) inside the hand's silhouette."""
    filled = ndimage.binary_fill_holes(hand)
    k = 2 * cfg.interior_erosion_px + 1
    interior = cv2.erode(filled.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    holes = interior & (np.asarray(depth_mm) <= 0)
    n = cv2.connectedComponents(holes.astype(np.uint8), connectivity=8)[0] - 1
    return int(holes.sum()), int(interior.sum()), int(n)


def plane_residuals(depth_mm: np.ndarray, region: np.ndarray, w: int) -> np.ndarray:
    """Unbiased residual std (mm) of the plane z = a + b du + c dv fitted in each w x w window
    lying wholly in ``region``: with centred coordinates the normal equations are diagonal, so
    every window's fit is a few box filters."""
    z = np.where(region, np.asarray(depth_mm, np.float64), 0.0)
    r = np.arange(w, dtype=np.float64) - w // 2
    ku = np.tile(r, (w, 1))
    ones = np.ones((w, w))
    n, suu = float(w * w), float((ku ** 2).sum())

    def box(a, kern):
        return cv2.filter2D(a, cv2.CV_64F, kern, borderType=cv2.BORDER_CONSTANT)

    full = box(region.astype(np.float64), ones) > n - 0.5
    s0, s2, su, sv = box(z, ones), box(z * z, ones), box(z, ku), box(z, ku.T.copy())
    ssr = s2 - s0 ** 2 / n - su ** 2 / suu - sv ** 2 / suu
    return np.sqrt(np.maximum(ssr[full], 0.0) / (n - 3.0))


def frame_stats(depth_mm: np.ndarray, K: Intrinsics, palm_px, cfg: StatsConfig = StatsConfig()) -> dict:
    """Every measurement of one frame, as raw per-pixel arrays and counts."""
    d = np.asarray(depth_mm, np.float64)
    hand, arm, z0 = hand_regions(d, K, palm_px, cfg)
    gaps = edge_gaps(d, hand, arm, cfg)
    holes, interior, blobs = interior_holes(d, hand, cfg)
    H, W = d.shape
    vv, uu = np.mgrid[0:H, 0:W]
    rad = K.fx * cfg.palm_radius_m * 1e3 / z0
    palm = hand & ((uu - palm_px[0]) ** 2 + (vv - palm_px[1]) ** 2 < rad ** 2)
    res = {w: plane_residuals(d, palm, w) for w in WINDOWS}
    return {"gaps": gaps, "holes": holes, "interior": interior, "blobs": blobs,
            "residual_mm": res, "palm_depth_mm": z0, "fx": K.fx}


def summarize(frames: list[dict]) -> dict:
    """The statistics over frames (of :func:`frame_stats`)."""
    cat = {k: np.concatenate([f["gaps"][k] for f in frames]) for k in ("gap", "side", "z_hand", "z_bg")}
    fx = frames[0]["fx"]
    out: dict = {"frames": len(frames), "edge_samples": int(len(cat["gap"]))}
    med = {}
    for i, s in enumerate(SIDES):
        g = cat["gap"][cat["side"] == i]
        med[s] = float(np.median(g)) if len(g) else float("nan")
        out[f"gap_{s}_px"] = [float(x) for x in np.percentile(g, [25, 50, 75])] if len(g) else None
        out[f"samples_{s}"] = int(len(g))
    vert = cat["gap"][cat["side"] >= 2]
    out["gap_vertical_px"] = [float(x) for x in np.percentile(vert, [25, 50, 75])] if len(vert) else None
    horiz = {s: med[s] for s in ("right", "left") if np.isfinite(med[s])}
    shadow = max(horiz, key=horiz.get) if horiz else None
    out["shadow_side"] = shadow
    # the hand's own share of the edge holes: half the gap of the side facing away from the
    # shadow (else of the vertical sides); the shadow's far end, on the background, has none
    other = {"right": "left", "left": "right"}.get(shadow)
    g_other = cat["gap"][cat["side"] == SIDES.index(other)] if other else np.empty(0)
    base = g_other if len(g_other) >= 50 else vert
    e = 0.5 * float(np.median(base)) if len(base) else 0.0
    if shadow is not None:
        k = cat["side"] == SIDES.index(shadow)
        w = fx * (1.0 / cat["z_hand"][k] - 1.0 / cat["z_bg"][k])      # px per mm of baseline
        out["baseline_mm"] = float(np.median((cat["gap"][k] - e) / np.maximum(w, 1e-9)))
    else:
        out["baseline_mm"] = None
    out["z_hand_mm"] = float(np.median(cat["z_hand"])) if len(cat["gap"]) else None
    out["z_bg_mm"] = float(np.median(cat["z_bg"])) if len(cat["gap"]) else None
    interior = sum(f["interior"] for f in frames)
    out["interior_holes_pct"] = 100.0 * sum(f["holes"] for f in frames) / max(interior, 1)
    out["hole_blobs_per_10k"] = 1e4 * sum(f["blobs"] for f in frames) / max(interior, 1)
    for w in WINDOWS:
        vals = [float(np.median(f["residual_mm"][w])) for f in frames if len(f["residual_mm"][w])]
        out[f"palm_residual_{w}x{w}_mm"] = float(np.median(vals)) if vals else None
    out["palm_depth_mm"] = float(np.median([f["palm_depth_mm"] for f in frames]))
    return out
