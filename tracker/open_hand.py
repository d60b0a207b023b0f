"""Fingertips of an open hand named by their order around the palm (for a (re)start).

Beyond the paper. Section 7 names a fingertip by the part label that dominates its path, and
the labels come from parsing against the previous pose (section 6). On a (re)start there is
no previous pose, only a guess (an open hand along the forearm), and on real hands that guess
is often off by a finger: the labels then name every tip one finger over. The paper's initial
pose is an open hand facing the camera, fingers spread. Its fingertips are the peaks of the
geodesic distance from the palm centre within the hand's silhouette, and their order around
the palm centre names them: the thumb is the end of the fan next to its widest inner gap
(thumb to index is the widest spread of an open hand), the others follow in order. Left and
right hands, palm or back to the camera, are all the same, as only the fan's order is used.

The geodesic runs in the image plane, scaled to metres at the palm's depth: for a hand facing
the camera that is the paper's geodesic without the depth noise, whose zig-zags and
flying-pixel gaps make the 3D one unreliable on real sensors.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import FingertipConfig, ShapeConfig
from .detect import Detection
from .fingertips import Fingertip
from .graph import SearchGraph, pixel_graph
from .model import FINGERS, HandModel, Pose, matrix_to_euler
from .parse import kabsch


def silhouette_geodesic(det: Detection, fx: float) -> np.ndarray:
    """Geodesic distance (m) from the palm centre inside ``det.mask`` (inf outside), over the
    pixel 8-neighbourhood, at the palm's depth."""
    mask = det.mask
    z = -float(det.palm_surface[2])
    H, W = mask.shape
    vv, uu = np.mgrid[:H, :W]
    flat = np.stack([uu * z / fx, vv * z / fx, np.zeros((H, W))], -1)
    g = pixel_graph(mask, flat, np.inf)
    src = g.nearest_vertex(det.palm_px)
    dist, _ = SearchGraph(g.neighbours, g.lengths8, src).search()
    out = np.full(mask.shape, np.inf)
    out[g.pixels[:, 0], g.pixels[:, 1]] = dist
    return out


def open_hand_fingertips(det: Detection, fx: float, config: FingertipConfig = FingertipConfig(),
                         scale: float = 1.0) -> dict[str, Fingertip] | None:
    """The five fingertips of an open hand in ``det`` (camera focal length ``fx`` in pixels),
    named by their order; None when the hand does not show five separate fingers.

    A fingertip is a peak of the geodesic distance, at least ``min_reach_m`` and
    ``peak_prominence_m`` above the saddle to any higher peak (lengths scaled by ``scale``);
    peaks within ``fan_half_angle_deg`` of the forearm's direction are the wrist's.
    """
    if not det.found or det.mask.sum() < 20:
        return None
    geo = silhouette_geodesic(det, fx)
    g = np.where(np.isfinite(geo), geo, 0.0).astype(np.float32)
    # local maxima, then only the prominent ones: a peak is the highest point of its part of
    # the level set {geodesic >= its own - prominence} (a bump on a finger's side shares its
    # part with the finger's tip)
    local = (g >= cv2.dilate(g, np.ones((3, 3), np.uint8))) & (g >= config.min_reach_m * scale)
    pv, pu = np.nonzero(local)
    order = np.argsort(-g[pv, pu])
    pv, pu = pv[order], pu[order]
    peaks: list[int] = []
    taken = np.zeros(g.shape, bool)
    for k in range(len(pv)):
        if taken[pv[k], pu[k]]:
            continue
        level = (g >= g[pv[k], pu[k]] - config.peak_prominence_m * scale).astype(np.uint8)
        _, lab = cv2.connectedComponents(level, connectivity=8)
        part = lab == lab[pv[k], pu[k]]
        if not taken[part].any():              # no higher peak in its part
            peaks.append(k)
        taken |= part
    pv, pu = pv[peaks], pu[peaks]
    off = np.stack([pu - det.palm_px[0], pv - det.palm_px[1]], 1).astype(float)
    if det.forearm_dir is not None:
        cos = off @ np.asarray(det.forearm_dir) / np.maximum(np.linalg.norm(off, axis=1), 1e-9)
        keep = cos < np.cos(np.radians(config.fan_half_angle_deg))
        pv, pu, off = pv[keep], pu[keep], off[keep]
    if len(pv) < len(FINGERS):
        return None
    top = np.argsort(-g[pv, pu])[:len(FINGERS)]           # the five farthest peaks
    pv, pu, off = pv[top], pu[top], off[top]
    # the fan in angular order; its widest gap is the wrist's side, thumb and pinky its ends
    ang = np.arctan2(off[:, 1], off[:, 0])
    o = np.argsort(ang)
    gaps = np.diff(np.concatenate([ang[o], ang[o[:1]] + 2 * np.pi]))   # gap after o[k]
    w = int(gaps.argmax())
    fan = np.roll(o, -(w + 1))                  # from one end of the fan to the other
    inner = np.roll(gaps, -(w + 1))[:-1]        # the four gaps inside the fan
    if inner[-1] > inner[0]:                    # the thumb's end has the wider inner gap
        fan = fan[::-1]
    index = np.full(det.mask.shape, -1)
    index[det.pixels[:, 0], det.pixels[:, 1]] = np.arange(len(det.pixels))
    tips = {}
    for name, k in zip(FINGERS, fan):
        i = index[pv[k], pu[k]]
        if i < 0:
            return None
        tips[name] = Fingertip(finger=name, position=det.points[i].copy(),
                               pixel=np.array([pu[k], pv[k]], float), geodesic=float(g[pv[k], pu[k]]),
                               confidence=1.0, path=np.zeros((0, 2), int))
    return tips


def open_hand_pose(tips: dict[str, Fingertip], det: Detection, model: HandModel,
                   limits_deg: np.ndarray) -> Pose:
    """The open hand (all local angles 0) whose fingertips and palm centre best fit ``tips``
    and the detected palm centre: the rotation of a least-squares rigid fit (Kabsch), its
    angles clipped to ``limits_deg`` (eq. (1)); the palm centre is the detected one."""
    n = len(model.table.angle_names)
    kin = model.forward(Pose(np.zeros(3), np.zeros(3), np.zeros(n)))
    src = np.vstack([kin.fingertips, np.zeros((1, 3))])
    dst = np.vstack([tips[f].position for f in FINGERS] + [det.palm_center])
    R, _ = kabsch(src, dst)
    lim = np.radians(np.asarray(limits_deg, float))
    rot = np.clip(matrix_to_euler(R), lim[:, 0], lim[:, 1])
    return Pose(det.palm_center.copy(), rot, np.zeros(n))


def reach_scale(tips: dict[str, Fingertip], det: Detection, model: HandModel) -> float:
    """The scale at which ``model``'s open hand reaches ``tips``: its scale times the median
    over the fingers of the detected palm-centre-to-tip distance over the model's. A first
    guess of the hand's size at a start; on the rendered hands it reads the true scale within
    2 %, on the real SR305 open hand (calibrated to 0.97) 0.89 to 0.98."""
    n = len(model.table.angle_names)
    kin = model.forward(Pose(np.zeros(3), np.zeros(3), np.zeros(n)))
    reach = np.linalg.norm(kin.fingertips, axis=1)
    seen = np.array([np.linalg.norm(tips[f].position - det.palm_center) for f in FINGERS])
    return float(model.shape.scale * np.median(seen / np.maximum(reach, 1e-9)))


def start_scales(tips: dict[str, Fingertip], det: Detection, model: HandModel,
                 config: ShapeConfig = ShapeConfig()) -> list[float]:
    """The scales a start on this open hand tries: ``model``'s, and those the detected palm
    circle's radius (against ``config.palm_radius_m``, the model's at scale 1) and the
    fingers' reach (:func:`reach_scale`) suggest, each when it differs from those before it
    by more than ``config.start_scale_step``; within ``config.scale_range``."""
    out = [model.shape.scale]
    for guess in (det.palm_radius_m / config.palm_radius_m, reach_scale(tips, det, model)):
        guess = float(np.clip(guess, *config.scale_range))
        if all(abs(guess / s - 1.0) > config.start_scale_step for s in out):
            out.append(guess)
    return out
