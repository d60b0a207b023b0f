"""The six synthetic sequences of the paper's section 9, with ground truth and sensor noise.

Each sequence is a list of :class:`~tracker.model.Pose`, smooth in time (minimum-jerk blends
between key poses), inside the static limits and, for the global rotation, inside the ranges of
the paper's eq. (1). :func:`render_sequence` renders any pose list to a recording with a
``labels/`` folder and a ``gt.jsonl`` holding the track-output keys of docs/conventions.md.
:func:`gesture_poses` makes motions the paper's sequences lack: held gestures (pointing, V,
a pinch, thumb up ...), far and near hands, the palm turned past edge-on.

The noise models (:mod:`tracker.noise`) imitate a Kinect v1 class structured-light sensor
(``kinect``), a Kinect v2 / Azure Kinect class time-of-flight one (``tof``) and the Intel
RealSense SR305 (``sr305``); each renders at its own camera's resolution and intrinsics.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .camera import Intrinsics, project
from .io import RecordingMeta, RecordingWriter
from .model import (ANGLE_INDEX, ANGLE_NAMES, FINGER_LABEL, FINGERS, JOINT_NAMES, HandModel,
                    HandShape, HandTable, Pose, apply_coupling, load_table)
from .noise import NOISES, KinectNoise, noise_model  # noqa: F401  (KinectNoise: used from here)
from .render import Renderer, Rendering

SEQUENCES = ("grasp", "abduction", "single-finger", "two-finger", "rotation", "grasp-rotation")
FPS = 30.0
BACKGROUND_MM = 2000.0  # a far wall behind the hand


# --------------------------------------------------------------------------- key poses

def _angles(**deg: float) -> np.ndarray:
    """Local angles (rad) from named degrees; derived angles follow the coupling table."""
    a = np.zeros(len(ANGLE_NAMES))
    for name, value in deg.items():
        a[ANGLE_INDEX[name]] = np.radians(value)
    return apply_coupling(a)


def _finger_flex(finger: str, amount: float) -> dict[str, float]:
    """Degrees of a natural flexion of ``finger``; ``amount`` 0 (open) .. 1 (curled)."""
    if finger == "thumb":
        return {"thumb_cmc_flex": 38 * amount, "thumb_cmc_abd": 12 * amount,
                "thumb_mcp_flex": 45 * amount}
    return {f"{finger}_mcp_flex": 82 * amount, f"{finger}_pip_flex": 98 * amount}


def _flexed(fingers: Iterable[str], amount: float = 1.0, base: dict | None = None) -> np.ndarray:
    deg = dict(base or {})
    for f in fingers:
        deg.update(_finger_flex(f, amount))
    return _angles(**deg)


OPEN = _angles()
FIST = _flexed(FINGERS)
SPREAD = _angles(index_mcp_abd=15, middle_mcp_abd=2, ring_mcp_abd=-10, pinky_mcp_abd=-20,
                 thumb_cmc_abd=40)
CLOSED = _angles(index_mcp_abd=-4, middle_mcp_abd=0, ring_mcp_abd=3, pinky_mcp_abd=4,
                 thumb_cmc_abd=-5)


def _min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 0 -> 1 (zero velocity and acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def _keyframes(keys: list[tuple[float, np.ndarray]], t: np.ndarray) -> np.ndarray:
    """Blend key vectors ``(time_s, value)`` at times ``t`` with minimum-jerk segments."""
    times = np.array([k[0] for k in keys])
    values = np.stack([k[1] for k in keys])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(keys) - 2)
    s = _min_jerk((t - times[i]) / np.maximum(times[i + 1] - times[i], 1e-9))
    return values[i] + s[:, None] * (values[i + 1] - values[i])


def _cycle(a: np.ndarray, b: np.ndarray, n: int, hold: float, move: float,
           start: float = 0.3) -> list[tuple[float, np.ndarray]]:
    """Key poses a -> b -> a repeated ``n`` times, holding each ``hold`` s, moving in ``move`` s."""
    keys, t = [(0.0, a)], start
    for _ in range(n):
        keys += [(t, a), (t + move, b), (t + move + hold, b), (t + 2 * move + hold, a)]
        t += 2 * (move + hold)
    return keys + [(t, a)]


def _sequence_of(gestures: list[np.ndarray], move: float = 0.7, hold: float = 0.3,
                 rest: float = 0.4) -> list[tuple[float, np.ndarray]]:
    """Open -> gesture -> open for each gesture in turn."""
    keys, t = [(0.0, OPEN)], rest
    for g in gestures:
        keys += [(t, OPEN), (t + move, g), (t + move + hold, g), (t + 2 * move + hold, OPEN)]
        t += 2 * move + hold + rest
    return keys + [(t, OPEN)]


def _wander(t: np.ndarray, rng: np.random.Generator, amplitude: np.ndarray,
            periods=(4.7, 7.3, 11.1)) -> np.ndarray:
    """Slow smooth drift: a sum of sinusoids with random phases, per column of ``amplitude``."""
    out = np.zeros((len(t), len(amplitude)))
    for p in periods:
        phase = rng.uniform(0, 2 * np.pi, len(amplitude))
        out += np.sin(2 * np.pi * t[:, None] / p + phase) / len(periods)
    return out * amplitude


def _rotation_sweep(t: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """rx, ry within +-15 deg and rz within +-90 deg (eq. 1), reaching the bounds."""
    lim = np.radians(load_table().global_limits_deg)       # rows rx, ry, rz
    ramp = _min_jerk(t / 1.0)                              # start at rest, no jump
    return np.stack([lim[0, 1] * np.sin(2 * np.pi * t / 3.0),
                     lim[1, 1] * np.sin(2 * np.pi * t / 4.0 + 0.8),
                     lim[2, 1] * np.sin(2 * np.pi * t / 8.0)], axis=1) * ramp[:, None] * scale


def sequence_poses(name: str, seed: int = 0, fps: float = FPS,
                   palm_center=(0.0, 0.0, -0.55)) -> list[Pose]:
    """The poses of synthetic sequence ``name`` (one of :data:`SEQUENCES`) at ``fps``.

    Parameters
    ----------
    name : str
        ``grasp`` (all fingers close and open), ``abduction`` (spread and close),
        ``single-finger`` (each finger flexes in turn), ``two-finger`` (two fingers flex
        together), ``rotation`` (open hand, global rotation over eq. (1)), ``grasp-rotation``.
    seed : int
        Seed of the small natural drift of the palm.
    """
    rng = np.random.default_rng(seed)
    if name == "grasp":
        keys = _cycle(OPEN, FIST, 3, hold=0.5, move=1.0)
    elif name == "abduction":
        keys = _cycle(CLOSED, SPREAD, 4, hold=0.4, move=0.8)
    elif name == "single-finger":
        keys = _sequence_of([_flexed([f]) for f in FINGERS])
    elif name == "two-finger":
        pairs = [("index", "middle"), ("middle", "ring"), ("ring", "pinky"), ("thumb", "index"),
                 ("index", "pinky")]
        keys = _sequence_of([_flexed(p) for p in pairs])
    elif name == "rotation":
        keys = [(0.0, OPEN), (10.0, OPEN)]
    elif name == "grasp-rotation":
        keys = _cycle(OPEN, FIST, 3, hold=0.4, move=1.1)
    else:
        raise ValueError(f"unknown sequence {name!r}; choose one of {', '.join(SEQUENCES)}")
    duration = keys[-1][0]
    t = np.arange(int(round(duration * fps))) / fps
    angles = _keyframes(keys, t)
    centers = np.asarray(palm_center) + _wander(t, rng, np.array([0.015, 0.012, 0.025]))
    if name in ("rotation", "grasp-rotation"):
        rot = _rotation_sweep(t)
    else:   # a hand held in the air is never quite still
        rot = _wander(t, rng, np.radians([4.0, 4.0, 8.0]))
    return [Pose(c, r, a) for c, r, a in zip(centers, rot, angles)]


#: held gestures beyond the six sequences (tracker.bench_motions): each from and back to the
#: open hand
GESTURES = {
    "point": _flexed(["thumb", "middle", "ring", "pinky"]),
    "v": _flexed(["thumb", "ring", "pinky"], base=dict(index_mcp_abd=12, middle_mcp_abd=-6)),
    "three": _flexed(["thumb", "pinky"], base=dict(index_mcp_abd=6)),
    "pinch": _angles(thumb_cmc_flex=30, thumb_cmc_abd=25, thumb_mcp_flex=25, index_mcp_flex=45,
                     index_pip_flex=55),
    "fist": FIST,
    "thumb-up": _flexed(["index", "middle", "ring", "pinky"]),
    "open": OPEN,
}


def gesture_poses(gestures: Iterable[str], frames: int | None = None, seed: int = 0,
                  drift_deg=(25.0, 25.0, 45.0), distance_m: float = 0.55, turn_deg: float = 0.0,
                  wrist_deg=None, fps: float = FPS) -> list[Pose]:
    """Poses of held ``gestures`` (names of :data:`GESTURES`), each from and back to the open
    hand: 0.6 s to it, held 0.4 s, 0.6 s back, 0.3 s open.

    ``drift_deg``: amplitudes of the global rotation's slow drift (rx, ry, rz); ``turn_deg``:
    the palm also turns about the hand's long axis (ry) by +-turn_deg over 6 s (rx's drift
    then a third); ``wrist_deg``: (flex, dev) amplitudes of wrist bends; ``distance_m`` of the
    palm from the camera. The first 1.5 s ramp the rotation in from rest.
    """
    keys, t = [(0.0, OPEN)], 0.5
    for name in gestures:
        if name not in GESTURES:
            raise ValueError(f"unknown gesture {name!r}; choose from {', '.join(GESTURES)}")
        g = GESTURES[name]
        keys += [(t, OPEN), (t + 0.6, g), (t + 1.0, g), (t + 1.6, OPEN)]
        t += 1.9
    keys.append((t, OPEN))
    n = int(round(t * fps)) if frames is None else int(frames)
    tt = np.arange(n) / fps
    angles = _keyframes(keys, tt)
    rng = np.random.default_rng(seed)
    centers = np.array([0.0, 0.0, -distance_m]) + _wander(tt, rng, np.array([0.03, 0.02, 0.04]))
    ramp = _min_jerk(tt / 1.5)[:, None]
    rot = _wander(tt, rng, np.radians(drift_deg)) * ramp
    if turn_deg:
        rot[:, 1] = np.radians(turn_deg) * np.sin(2 * np.pi * tt / 6.0) * ramp[:, 0]
        rot[:, 0] *= 0.3
    if wrist_deg is not None:
        idx = [ANGLE_INDEX["wrist_flex"], ANGLE_INDEX["wrist_dev"]]
        angles[:, idx] = np.radians(wrist_deg) * np.stack([np.sin(2 * np.pi * tt / 3.7),
                                                           np.sin(2 * np.pi * tt / 2.9)], 1)
    return [Pose(c, r, a) for c, r, a in zip(centers, rot, angles)]


# --------------------------------------------------------------------------- ground truth

def built_table(finger_radii: float = 1.0, palm_width: float = 1.0) -> HandTable:
    """The assets table for a hand of another build than the model's: every finger's radii
    times ``finger_radii``; the palm ``palm_width`` times as wide (its blobs' centres and radii
    across the hand, and the fingers' bases with them). Lengths, limits and coupling are the
    table's. For synthetic hands the tracker's model does not describe: its shape estimate
    (tracker.shape) fits the scale and the finger lengths only."""
    import copy
    from dataclasses import replace

    table = load_table()
    raw = copy.deepcopy(table.raw)
    for g in raw["fingers"].values():
        g["radii"] = [r * finger_radii for r in g["radii"]]
        g["base"][0] *= palm_width
    for centre, radii in raw["palm"]["blobs"]:
        centre[0] *= palm_width
        radii[0] *= palm_width
    return replace(table, raw=raw)


def fingertip_visibility(tips_px: np.ndarray, tip_depth_mm: np.ndarray, r: Rendering,
                         tol_mm: float = 8.0, radius_px: int = 1) -> np.ndarray:
    """Whether each fingertip is seen: near its projection, a pixel of its finger at its depth.

    ``tol_mm`` is about a fingertip's radius: at a silhouette the skin next to the tip point is up
    to a radius in front of it, while a tip curled behind its own phalanx (a fist) is farther.
    """
    h, w = r.labels.shape
    vis = np.zeros(len(FINGERS), bool)
    for i, f in enumerate(FINGERS):
        u, v = np.round(tips_px[i]).astype(int)
        u0, u1, v0, v1 = max(u - radius_px, 0), min(u + radius_px + 1, w), max(v - radius_px, 0), \
            min(v + radius_px + 1, h)
        if u0 >= u1 or v0 >= v1:
            continue
        lab, dep = r.labels[v0:v1, u0:u1], r.depth_mm[v0:v1, u0:u1]
        vis[i] = bool(np.any((lab == FINGER_LABEL[f]) & (np.abs(dep - tip_depth_mm[i]) < tol_mm)))
    return vis


def ground_truth(frame: int, t: float, pose: Pose, model: HandModel, r: Rendering,
                 K: Intrinsics) -> dict:
    """One gt.jsonl object: the track-output keys of docs/conventions.md, plus ``joints``."""
    kin = model.forward(pose)
    tips = kin.fingertips
    px = project(tips, K)
    vis = fingertip_visibility(px, -tips[:, 2] * 1e3, r)
    gt = {"frame": frame, "t": round(t, 6), "hand_found": bool((r.labels > 0).any())}
    gt.update(pose.to_json())
    gt["fingertips"] = {f: tips[i].tolist() if vis[i] else None for i, f in enumerate(FINGERS)}
    gt["fingertips_px"] = {f: px[i].tolist() if vis[i] else None for i, f in enumerate(FINGERS)}
    gt["model_fingertips"] = {f: tips[i].tolist() for i, f in enumerate(FINGERS)}
    gt["joints"] = {n: kin.joints[j].tolist() for j, n in enumerate(JOINT_NAMES)}
    return gt


def render_sequence(poses: list[Pose], out: str | Path, shape: HandShape = HandShape(),
                    K: Intrinsics | None = None, noise: str = "none", seed: int = 0,
                    overwrite: bool = False, extra_meta: dict | None = None,
                    progress: Callable[[Iterable], Iterable] | None = None) -> Path:
    """Render ``poses`` to a recording at ``out`` with labels and ground truth.

    Parameters
    ----------
    K : the camera; by default the noise model's (:func:`tracker.noise.camera_of`), which the
        noise model also expects.
    noise : one of :data:`tracker.noise.NOISES`: ``"none"``, ``"kinect"``, ``"tof"``,
        ``"sr305"``. The recording's depth unit is the model's (0.125 mm for ``sr305``).
    overwrite : replace an existing recording at ``out`` (refused otherwise).
    progress : optional wrapper of the frame iterator (e.g. ``tqdm``).
    """
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {', '.join(NOISES)}, got {noise!r}")
    sensor = noise_model(noise)
    K = K or (Intrinsics.kinect_qvga() if sensor is None else sensor.camera)
    unit = 1.0 if sensor is None else sensor.depth_unit_mm
    model = HandModel(shape)
    meta = RecordingMeta(width=K.width, height=K.height, intrinsics=K, depth_unit_mm=unit,
                         fps=FPS, hand=shape.hand, source="synthetic",
                         extra={"noise": noise, "seed": seed, "scale": shape.scale,
                                **(extra_meta or {})})
    rng = np.random.default_rng(seed + 7919)
    frames = range(len(poses))
    with Renderer(K, model, background_mm=BACKGROUND_MM) as renderer, \
            RecordingWriter(out, meta, overwrite=overwrite) as writer:
        for i in (progress(frames) if progress else frames):
            r = renderer.render(poses[i], with_points=False)
            depth = r.depth_mm if sensor is None else sensor.apply(r.depth_mm, rng)
            t = i / FPS
            writer.write(depth, labels=r.labels, gt=ground_truth(i, t, poses[i], model, r, K), t=t)
    return Path(out)


def read_poses(path: str | Path) -> list[Pose]:
    """Poses from a JSON-lines file (docs/conventions.md pose keys); ValueError names the bad line."""
    import json

    from .model import limit_violations

    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror or e})") from None
    poses = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
            if not isinstance(obj, dict):
                raise ValueError("expected a JSON object")
            pose = Pose.from_json(obj)
        except ValueError as e:   # json.JSONDecodeError is a ValueError
            raise ValueError(f"{path} line {n}: {e}") from None
        bad = limit_violations(pose)
        if bad:
            raise ValueError(f"{path} line {n}: {bad[0]}" + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""))
        if pose.palm_center[2] >= -0.05:
            raise ValueError(f"{path} line {n}: palm_center z must be < -0.05 m (in front of the camera)")
        poses.append(pose)
    if not poses:
        raise ValueError(f"{path}: no poses in the file")
    return poses
