"""Pictures of depth frames, part labels and fingertips (for ``show``, docs and benchmarks)."""

from __future__ import annotations

import cv2
import numpy as np

from .model import FINGERS, FINGER_LABEL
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
    """RGB picture of a part-label image (DESIGN.md labels), background white."""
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
