"""Readings that belong to no surface, dropped before detection (beyond the paper).

A time-of-flight pixel whose footprint straddles a depth edge reads a depth between the two
surfaces (a *flying* or mixed pixel; Sarbolandi et al. 2015, "Kinect range sensing:
structured-light versus time-of-flight Kinect", CVIU 139, find them at every jump edge of the
Kinect v2). Such readings float in the gap beside every finger, where the model has nothing:
they bridge fingers to the background for the detection, draw labels in the parsing and pull
the refinement. Structured-light cameras have fewer, but their edges also hold isolated
readings off the surface.

A reading on a surface has neighbours on the same surface: along it, the depth changes by at
most the pixel's footprint times the tangent of the surface's turn from the ray. A mixed
reading's depth depends on how much of its footprint each surface covers, so its neighbours
rarely agree with it. :func:`drop_flying_pixels` keeps a reading when at least
``min_support`` of its 8 neighbours lie within ``tolerance`` of it, with

    tolerance = max(min_tolerance_mm, slope * z / fx)        (z / fx: the footprint, mm)

so that surfaces turned up to atan(slope) from the ray keep their readings.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import CleanConfig

#: the 8 neighbours' offsets (dv, du)
_NEIGHBOURS = tuple((dv, du) for dv in (-1, 0, 1) for du in (-1, 0, 1) if (dv, du) != (0, 0))


def neighbour_support(depth_mm: np.ndarray, tolerance_mm: np.ndarray | float) -> np.ndarray:
    """How many of each pixel's 8 neighbours hold a reading within ``tolerance_mm`` (scalar or
    per pixel, less than the pixel's depth) of its own (uint8; meaningless where the pixel has
    no reading)."""
    f = np.ascontiguousarray(depth_mm, np.float32)
    H, W = f.shape
    tol = np.ascontiguousarray(np.broadcast_to(np.asarray(tolerance_mm, np.float32), f.shape))
    p = cv2.copyMakeBorder(f, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    support = np.zeros((H, W), np.uint8)
    for dv, du in _NEIGHBOURS:
        n = p[1 + dv:1 + dv + H, 1 + du:1 + du + W]
        # (a neighbour without a reading differs by the pixel's whole depth: never within)
        close = cv2.compare(cv2.absdiff(n, f), tol, cv2.CMP_LE)      # 255 where within
        support = cv2.add(support, cv2.bitwise_and(close, 1))
    return support


def drop_flying_pixels(depth_mm: np.ndarray, fx: float, config: CleanConfig = CleanConfig()) -> np.ndarray:
    """A copy of ``depth_mm`` (mm, 0 = no reading) without the readings that too few of their
    neighbours agree with (module doc); ``fx`` is the focal length of ``depth_mm`` (px)."""
    d = np.asarray(depth_mm)
    if config.min_support <= 0:
        return d
    f = d.astype(np.float32)
    tol = np.maximum(np.float32(config.min_tolerance_mm), np.float32(config.slope / fx) * f)
    out = d.copy()
    out[(f > 0) & (neighbour_support(f, tol) < config.min_support)] = 0
    return out
