"""Pinhole intrinsics and depth <-> point conversions in the paper's camera frame.

Camera frame (docs/conventions.md): right-handed, X right, Y up, Z toward the viewer, so every point in
front of the camera has z < 0. Pixel (u, v) has u to the right, v down, origin at the centre of
the top-left pixel. Depth images store millimetres along the optical axis; code uses metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image of ``width`` x ``height`` pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def kinect_qvga(cls) -> "Intrinsics":
        """A Kinect-class sensor at 320 x 240 (fx = fy = 285 px), as in the paper's section 9."""
        return cls(fx=285.0, fy=285.0, cx=159.5, cy=119.5, width=320, height=240)

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera resampled to ``width`` x ``height`` (pixel centres kept aligned)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            fx=self.fx * sx, fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
            width=int(width), height=int(height),
        )

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    @property
    def matrix(self) -> np.ndarray:
        """The 3 x 3 matrix K (for image coordinates with v down and depth positive)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def project(points: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Project camera-frame points (..., 3) in metres to pixel coordinates (..., 2).

    Inverse of :func:`backproject`: u = cx + fx x / d, v = cy - fy y / d with d = -z.
    """
    p = np.asarray(points, dtype=np.float64)
    d = -p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.cx + K.fx * p[..., 0] / d
        v = K.cy - K.fy * p[..., 1] / d
    return np.stack([u, v], axis=-1)


def backproject(u: np.ndarray, v: np.ndarray, depth_m: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Points (..., 3) of pixels (u, v) with depth ``depth_m`` metres along the optical axis.

    docs/conventions.md: x = (u - cx) d / fx, y = -(v - cy) d / fy, z = -d.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    x = (np.asarray(u, dtype=np.float64) - K.cx) * d / K.fx
    y = -(np.asarray(v, dtype=np.float64) - K.cy) * d / K.fy
    return np.stack([x, y, -d], axis=-1)


def depth_to_points(depth_mm: np.ndarray, K: Intrinsics, mask: np.ndarray | None = None):
    """Point cloud of a depth image.

    Parameters
    ----------
    depth_mm : (H, W) array
        Depth in millimetres, 0 where there is no reading.
    K : Intrinsics
    mask : (H, W) bool array, optional
        Only these pixels (and only those with a reading) are back-projected.

    Returns
    -------
    points : (N, 3) float64 array, metres, camera frame.
    pixels : (N, 2) int array of (v, u) = (row, column), in row-major order.
    """
    depth_mm = np.asarray(depth_mm)
    valid = depth_mm > 0
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    pts = backproject(u, v, depth_mm[v, u].astype(np.float64) * 1e-3, K)
    return pts, np.stack([v, u], axis=1)
