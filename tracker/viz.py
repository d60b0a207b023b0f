"""Pictures of depth frames, part labels and fingertips (for ``show``, docs and benchmarks)."""

from __future__ import annotations

import cv2
import numpy as np

from .model import FINGERS, FINGER_LABEL, LABELS
from .render import PART_COLORS

_PALETTE = np.zeros((256, 3), np.uint8)
for _label, _rgb in PART_COLORS.items():
    _PALETTE[_label] = _rgb


def depth_image(depth_mm: np.ndarray, near_mm: float | None = None,
                span_mm: float = 300.0) -> np.ndarray:
    """RGB picture of a depth frame: near is warm, far is cold, no reading is black.

    The colour range starts at the nearest reading (a robust 0.5 % quantile, so one speckle does
    not wash out the image) and covers ``span_mm``; farther pixels are drawn in grey.
    """
    d = np.asarray(depth_mm, dtype=np.float64)
    valid = d > 0
    rgb = np.zeros(d.shape + (3,), np.uint8)
    if not valid.any():
        return rgb
    near = np.quantile(d[valid], 0.005) if near_mm is None else near_mm
    s = np.clip((d - near) / span_mm, 0.0, 1.0)
    colored = cv2.applyColorMap((255 * (1.0 - s)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    far = valid & (d > near + span_mm)
    rgb[valid] = colored[valid]
    rgb[far] = 90
    return rgb


def label_image(labels: np.ndarray) -> np.ndarray:
    """RGB picture of a part-label image (docs/conventions.md labels), background white."""
    rgb = _PALETTE[np.asarray(labels, dtype=np.uint8)]
    rgb[labels == 0] = 255
    return rgb


def draw_fingertips(rgb: np.ndarray, tips_px: dict, radius: int = 3) -> np.ndarray:
    """Circles at fingertip pixels ``{finger: [u, v] | None}`` in the finger's colour."""
    out = np.ascontiguousarray(rgb.copy())
    for f in FINGERS:
        uv = tips_px.get(f)
        if uv is None:
            continue
        c = tuple(int(x) for x in PART_COLORS[FINGER_LABEL[f]])
        center = (int(round(uv[0])), int(round(uv[1])))
        cv2.circle(out, center, radius + 1, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.circle(out, center, radius, c, -1, cv2.LINE_AA)
    return out


def caption(rgb: np.ndarray, text: str) -> np.ndarray:
    """The picture with a one-line caption band above it."""
    h = 18
    band = np.full((h, rgb.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, rgb])


def grid(images: list[np.ndarray], columns: int, pad: int = 4) -> np.ndarray:
    """Tile equally sized RGB pictures into rows of ``columns``, white between them."""
    h, w = images[0].shape[:2]
    rows = -(-len(images) // columns)
    out = np.full((rows * (h + pad) + pad, columns * (w + pad) + pad, 3), 255, np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, columns)
        out[pad + r * (h + pad):pad + r * (h + pad) + h, pad + c * (w + pad):pad + c * (w + pad) + w] = im
    return out


def save_png(path, rgb: np.ndarray) -> None:
    """Write an RGB picture; OSError with the path when it cannot be written."""
    ok = cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise OSError(f"{path}: could not write the picture (is the folder there and writable?)")


_SERIES_COLORS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189),
                  (140, 86, 75)]


def line_plot(series: dict[str, np.ndarray], title: str, ylabel: str, size=(520, 220),
              hline: float | None = None, hline_label: str = "", y_max: float | None = None) -> np.ndarray:
    """A small line chart (RGB) of per-frame values: one line per series, frames along x.

    ``hline`` draws a dashed reference level (e.g. the paper's mean) labelled ``hline_label``.
    """
    w, h = size
    left, right, top, bottom = 44, 10, 22, 26
    img = np.full((h, w, 3), 255, np.uint8)
    vals = [np.asarray(v, float) for v in series.values()]
    n = max((len(v) for v in vals), default=1)
    finite = np.concatenate([v[np.isfinite(v)] for v in vals] + [np.zeros(1)])
    top_val = y_max if y_max is not None else max(float(np.percentile(finite, 99)) * 1.1,
                                                  (hline or 0) * 1.2, 1e-6)
    pw, ph = w - left - right, h - top - bottom

    def xy(i, y):
        return (int(left + pw * i / max(n - 1, 1)), int(top + ph * (1 - min(max(y, 0), top_val) / top_val)))

    cv2.rectangle(img, (left, top), (left + pw, top + ph), (0, 0, 0), 1)
    for k in range(5):
        y = top_val * k / 4
        p = xy(0, y)
        cv2.line(img, (left - 3, p[1]), (left, p[1]), (0, 0, 0), 1)
        cv2.putText(img, f"{y:.1f}", (2, p[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    if hline is not None:
        y = xy(0, hline)[1]
        for x in range(left, left + pw, 8):
            cv2.line(img, (x, y), (min(x + 4, left + pw), y), (120, 120, 120), 1)
        cv2.putText(img, hline_label, (left + 4, y - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (90, 90, 90), 1, cv2.LINE_AA)
    for c, (name, v) in enumerate(series.items()):
        col = _SERIES_COLORS[c % len(_SERIES_COLORS)]
        pts = [xy(i, y) for i, y in enumerate(v) if np.isfinite(y)]
        if len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32)], False, col, 1, cv2.LINE_AA)
        cv2.putText(img, name, (left + pw - 70, top + 12 + 12 * c), cv2.FONT_HERSHEY_SIMPLEX, 0.35, col, 1, cv2.LINE_AA)
    cv2.putText(img, title, (left, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"frame (0 .. {n - 1})    {ylabel}", (left, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                (0, 0, 0), 1, cv2.LINE_AA)
    return img


def bar_plot(names: list[str], series: dict[str, list], title: str, xlabel: str,
             width: int = 720, bar_px: int = 5) -> np.ndarray:
    """Horizontal grouped bars (RGB): one group per name, one bar per series, values along x.

    NaN values draw no bar; each bar is labelled with its value.
    """
    left, right, top, bottom, gap = 190, 50, 36, 24, 6
    k = len(series)
    group = k * bar_px + gap
    h = top + bottom + group * len(names)
    img = np.full((h, width, 3), 255, np.uint8)
    vals = np.array([[np.nan if v is None else float(v) for v in s] for s in series.values()], float)
    finite = vals[np.isfinite(vals)]
    top_val = max(float(finite.max()) * 1.05, 1e-6) if finite.size else 1.0
    pw = width - left - right
    cv2.putText(img, title, (8, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    for c, name in enumerate(series):
        col = _SERIES_COLORS[c % len(_SERIES_COLORS)]
        x = left + 130 * c
        cv2.rectangle(img, (x, 22), (x + 10, 30), col, -1)
        cv2.putText(img, name, (x + 14, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.35, col, 1, cv2.LINE_AA)
    for i, name in enumerate(names):
        y0 = top + i * group
        cv2.putText(img, name[:30], (4, y0 + k * bar_px // 2 + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.33,
                    (0, 0, 0), 1, cv2.LINE_AA)
        for c in range(k):
            v = vals[c, i]
            if not np.isfinite(v):
                continue
            y = y0 + c * bar_px
            x1 = left + int(pw * min(max(v, 0.0), top_val) / top_val)
            cv2.rectangle(img, (left, y), (max(x1, left + 1), y + bar_px - 2),
                          _SERIES_COLORS[c % len(_SERIES_COLORS)], -1)
            cv2.putText(img, f"{v:.1f}", (x1 + 3, y + bar_px), cv2.FONT_HERSHEY_SIMPLEX, 0.25,
                        (60, 60, 60), 1, cv2.LINE_AA)
    cv2.line(img, (left, top - 2), (left, h - bottom), (0, 0, 0), 1)
    cv2.putText(img, f"{xlabel} (0 .. {top_val:.1f})", (left, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                (0, 0, 0), 1, cv2.LINE_AA)
    return img


# bones of the skeleton drawing: wrist -> each finger's first joint, then along the finger
_SKELETON = [(0, 1 + 4 * i) for i in range(5)] + [(1 + 4 * i + k, 2 + 4 * i + k)
                                                   for i in range(5) for k in range(3)]


def draw_skeleton(rgb: np.ndarray, joints_px: np.ndarray, thickness: int = 1) -> np.ndarray:
    """The model skeleton (21 joints in JOINT_NAMES order, pixels) drawn over a picture."""
    out = np.ascontiguousarray(rgb.copy())
    for a, b in _SKELETON:
        finger = FINGERS[(max(a, b) - 1) // 4]
        col = tuple(int(x) for x in PART_COLORS[FINGER_LABEL[finger]]) if a else (40, 40, 40)
        pa, pb = tuple(int(round(x)) for x in joints_px[a]), tuple(int(round(x)) for x in joints_px[b])
        cv2.line(out, pa, pb, (0, 0, 0), thickness + 2, cv2.LINE_AA)
        cv2.line(out, pa, pb, col, thickness, cv2.LINE_AA)
    for p in joints_px:
        cv2.circle(out, tuple(int(round(x)) for x in p), 2, (255, 255, 255), -1, cv2.LINE_AA)
    return out


def fit_picture(depth_mm: np.ndarray, hand_mask: np.ndarray, model_labels: np.ndarray,
                crop: int | None = 24) -> np.ndarray:
    """The posed model over the depth (label-free fit, :mod:`tracker.fit`).

    The depth is grey; where the model lies over the hand's readings it is drawn in its
    part colours; palm and fingers where the camera sees no hand are dark blue, the model's
    forearm there light grey (the measure leaves it out), hand readings the model leaves
    unexplained bright red. ``crop``: cut to the hand and model's box plus this margin (px);
    None keeps the whole frame.
    """
    d = np.asarray(depth_mm, float)
    g = depth_image(d)
    rgb = (0.35 * g + 0.65 * g.mean(-1, keepdims=True)).astype(np.uint8)
    model = model_labels > 0
    both = model & hand_mask
    rgb[both] = (0.35 * rgb[both] + 0.65 * _PALETTE[model_labels[both]]).astype(np.uint8)
    rgb[model & ~hand_mask] = (30, 40, 150)
    rgb[(model_labels == LABELS["forearm"]) & ~hand_mask] = (200, 200, 210)
    rgb[hand_mask & ~model] = (255, 40, 40)
    if crop is None:
        return rgb
    ys, xs = np.nonzero(model | hand_mask)
    if not len(ys):
        return rgb
    H, W = d.shape
    y0, y1 = max(0, ys.min() - crop), min(H, ys.max() + crop + 1)
    x0, x1 = max(0, xs.min() - crop), min(W, xs.max() + crop + 1)
    return rgb[y0:y1, x0:x1]


def fit_tile(picture: np.ndarray, size: int, text: str) -> np.ndarray:
    """A fit picture letterboxed into a ``size`` x ``size`` tile with a caption."""
    h, w = picture.shape[:2]
    s = size / max(h, w)
    im = cv2.resize(picture, (max(1, int(w * s)), max(1, int(h * s))), interpolation=cv2.INTER_NEAREST)
    tile = np.full((size, size, 3), 255, np.uint8)
    oy, ox = (size - im.shape[0]) // 2, (size - im.shape[1]) // 2
    tile[oy:oy + im.shape[0], ox:ox + im.shape[1]] = im
    return caption(tile, text)
