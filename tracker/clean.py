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

so that surfaces turned up to atan(slope) from the ray keep their readings. Along an edge,
though, neighbouring mixed readings often agree with each other (the edge crosses their
footprints at about the same place), and one neighbour is enough; so a reading is also
dropped when it lies between the edge's two surfaces, with a neighbour nearer by more than
the tolerance and another farther by more (:func:`between_surfaces`): a reading on either
surface has the step on one side only. Only on frames that mix, where such readings are at
least ``between_share`` of those beside a step: on the ToF camera model 29 to 36 %, on the
SR305 (real and modelled) and the Kinect model 0 to 6.5 %, the few there lying on steep
surfaces. (Measured on the ToF model: 99 % of the flying readings around a hand dropped,
against 83 %; its grasp cell of ``bench variation`` 1.71 -> 1.28 deg. Applied on every frame,
the 0 to 5 readings a real SR305 frame has changed which start won on two of its eleven
gesture frames.)

A frame wider than the tracker's working width is reduced by a whole factor (a 512 x 424
time-of-flight frame to 256 x 212, a 640 x 480 one to 320 x 240). Subsampling kept one
reading of each block and threw the other three away. :func:`reduce_depth` bins instead:
each working pixel is the mean of its block's readings that lie on the surface of the one
subsampling keeps (within the tolerance above), or none when that reading is a mixed one
(judged at the input's resolution, where a mixed reading is a single pixel). On one surface
that halves the range noise of a 2 x 2 block; at a depth edge the other surface's readings
are left out, so the silhouette stays where subsampling put it. A binned frame is not judged
again for readings between surfaces: each block takes one surface, so a binned reading between
two is a steep surface's (on the real SR305 open hand's frame 7, 99 of the 563 binned readings
beside a step, 18 %, where at 640 x 480 there are 6).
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


def between_surfaces(depth_mm: np.ndarray, tolerance_mm: np.ndarray | float,
                     min_share: float = 0.0) -> np.ndarray:
    """Readings with a neighbour (of 8) nearer by more than ``tolerance_mm`` and another
    farther by more: a mixed reading lies between the two surfaces of a depth edge, while a
    reading on either surface has the step on one side only (bool). None (all False) when they
    are fewer than ``min_share`` of the readings beside a step: a camera that does not mix
    (structured light) has a few on steep surfaces, which are the surface's."""
    f = np.ascontiguousarray(depth_mm, np.float32)
    tol = np.broadcast_to(np.asarray(tolerance_mm, np.float32), f.shape)
    valid = cv2.compare(f, 0.0, cv2.CMP_GT)                     # 255 where a reading
    big = f.copy()
    big[valid == 0] = np.inf                                    # no reading is never nearer
    k = np.ones((3, 3), np.uint8)
    near = cv2.compare(cv2.erode(big, k, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf),
                       cv2.subtract(f, tol), cv2.CMP_LT)
    far = cv2.compare(cv2.dilate(f, k, borderType=cv2.BORDER_CONSTANT, borderValue=0),
                      cv2.add(f, tol), cv2.CMP_GT)
    near = cv2.bitwise_and(near, valid)
    between = cv2.bitwise_and(near, far)
    if min_share > 0 and cv2.countNonZero(between) < \
            min_share * cv2.countNonZero(cv2.bitwise_and(cv2.bitwise_or(near, far), valid)):
        return np.zeros(f.shape, bool)
    return between > 0


def drop_flying_pixels(depth_mm: np.ndarray, fx: float, config: CleanConfig = CleanConfig(),
                       between: bool = True) -> np.ndarray:
    """A copy of ``depth_mm`` (mm, 0 = no reading) without the readings that too few of their
    neighbours agree with and, with ``between``, on a frame that mixes, those between two
    surfaces (``config.between_share``; module doc); ``fx`` is the focal length of
    ``depth_mm`` (px). A frame binned by :func:`reduce_depth` is passed with ``between``
    False: its mixed readings were judged at the camera's resolution."""
    d = np.asarray(depth_mm)
    if config.min_support <= 0:
        return d
    f = d.astype(np.float32)
    tol = _tolerance_mm(f, fx, config)
    out = d.copy()
    drop = (f > 0) & (neighbour_support(f, tol) < config.min_support)
    if between and config.between_share < 1:
        drop |= between_surfaces(f, tol, config.between_share)
    out[drop] = 0
    return out


def drop_mixed_readings(depth_mm: np.ndarray, fx: float, config: CleanConfig = CleanConfig()) -> np.ndarray:
    """A copy of ``depth_mm`` without the readings between two surfaces, on a frame that mixes
    (:func:`between_surfaces`, ``config.between_share``): for a frame about to be resized,
    at the camera's resolution, where a mixed reading is a single pixel."""
    f = np.asarray(depth_mm, np.float32)
    if config.between_share >= 1:
        return f
    return np.where(between_surfaces(f, _tolerance_mm(f, fx, config), config.between_share), np.float32(0), f)


def _tolerance_mm(depth_mm: np.ndarray, fx: float, config: CleanConfig) -> np.ndarray:
    """max(min_tolerance_mm, slope x footprint) per reading (module doc)."""
    return np.maximum(np.float32(config.min_tolerance_mm), np.float32(config.slope / fx) * depth_mm)


def reduce_depth(depth_mm: np.ndarray, step: int, fx: float, config: CleanConfig = CleanConfig()) -> np.ndarray:
    """A frame at 1 / ``step`` of its size for tracking (module doc; float32 mm, 0 = no reading),
    (H // step, W // step): a last partial block is left out.

    Working pixel (u', v') is the mean of the readings of the input's ``step`` x ``step`` block
    from (step u', step v') that lie within the tolerance of its first reading (the one that
    subsampling keeps), or 0 when that reading has fewer than ``min_support`` of its 8
    neighbours on its surface (a mixed reading, judged at the input's resolution, ``fx`` in
    px). On one surface the noise of a reading falls by a factor ``step``; at a depth edge the
    other surface's readings are left out. ``config.bin`` False: plain subsampling.
    """
    d = np.asarray(depth_mm, np.float32)
    s = int(step)
    if s <= 1:
        return d
    h, w = d.shape[0] // s, d.shape[1] // s
    if not config.bin:
        return d[:h * s:s, :w * s:s]
    p = cv2.copyMakeBorder(d, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)

    def at(dv, du):         # the input pixels (s v' + dv, s u' + du), shape (h, w)
        return np.ascontiguousarray(p[1 + dv:1 + dv + h * s:s, 1 + du:1 + du + w * s:s])

    first = at(0, 0)
    tol = _tolerance_mm(first, fx, config)
    total, count = first.copy(), np.ones((h, w), np.float32)
    support = np.zeros((h, w), np.uint8)
    for dv in range(-1, s):
        for du in range(-1, s):
            if dv == du == 0:
                continue
            x = at(dv, du)
            # 255 where on the first reading's surface (a 0 differs by the whole depth)
            on = cv2.compare(cv2.absdiff(x, first), tol, cv2.CMP_LE)
            if dv >= 0 and du >= 0:                        # one of the block's readings
                cv2.add(total, x, dst=total, mask=on)
                cv2.add(count, 1.0, dst=count, mask=on)
            if dv <= 1 and du <= 1:                        # one of the first's 8 neighbours
                support = cv2.add(support, cv2.bitwise_and(on, 1))
    keep = (first > 0) & (support >= config.min_support)
    if config.between_share < 1:
        keep &= ~between_surfaces(d, _tolerance_mm(d, fx, config), config.between_share)[:h * s:s, :w * s:s]
    return np.where(keep, total / count, np.float32(0))
