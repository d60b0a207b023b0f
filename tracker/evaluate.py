"""Tracking a recording to the track output, and the metrics of docs/conventions.md against the truth."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .io import RecordingError, RecordingReader
from .model import FINGER_ANGLE_NAMES, FINGERS, WRIST_ANGLES

TIP_RADIUS_M = 0.02   # a detected fingertip within this of the true one, with its name, is found


@dataclass
class TrackSummary:
    frames: int
    tracked: int                       # frames with a hand found
    skipped: list = field(default_factory=list)   # (frame, reason) of frames that could not be read
    timing_ms: dict = field(default_factory=dict)  # stage -> median ms
    lines: list = field(default_factory=list)      # the track-output objects, when ``out`` is None
    wall_s: float = 0.0                            # wall clock of the frames' loop (reading included)

    @property
    def fps(self) -> float:
        """Frames tracked per second of wall clock (reading, tracking and writing)."""
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")


def track_recording(rec_path: str | Path, out: str | Path | None, hand: str | None = None,
                    overwrite: bool = False, progress: Callable[[Iterable], Iterable] | None = None,
                    warn: Callable[[str], None] | None = None, tracker_kw: dict | None = None) -> TrackSummary:
    """Track every frame of a recording; write one track-output line per frame to ``out``.

    A frame that cannot be read (truncated, wrong type, ...) is reported through ``warn`` and
    written as ``{"frame": i, "hand_found": false, "skipped": reason}``; tracking goes on.
    ``hand`` defaults to the recording's (right when unknown). ``out`` is never overwritten
    unless ``overwrite``; with ``out`` None the lines are kept in ``TrackSummary.lines``.
    """
    from .pipeline import Tracker

    rec = RecordingReader(rec_path)
    hand = hand or (rec.meta.hand if rec.meta.hand in ("right", "left") else "right")
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        if out_path.is_dir():
            raise ValueError(f"{out_path}: is a folder; give the name of a .jsonl file")
        if out_path.exists() and not overwrite:
            raise ValueError(f"{out_path}: exists; refusing to overwrite it (pass --overwrite)")
        out_path.parent.mkdir(parents=True, exist_ok=True)
    warn = warn or (lambda msg: print(msg, file=sys.stderr))
    times = rec.timestamps
    summary = TrackSummary(frames=len(rec), tracked=0)
    stage_ms: dict[str, list] = {}
    with Tracker(rec.intrinsics, hand=hand, fps=rec.meta.fps, **(tracker_kw or {})) as tracker, \
            (open(out_path, "w") if out_path else contextlib.nullcontext()) as fh:
        frames = range(len(rec))
        t0 = time.perf_counter()
        for i in (progress(frames) if progress else frames):
            try:
                depth = rec.depth_mm(i)
            except RecordingError as e:
                summary.skipped.append((i, e.problem))
                warn(f"warning: {e}; frame {i} skipped")
                line = {"frame": i, "t": float(times[i]), "hand_found": False, "skipped": e.problem}
            else:
                state = tracker.update(depth, t=float(times[i]))
                state.frame = i
                line = state.to_json()
                summary.tracked += int(state.hand_found)
                if state.hand_found:
                    for k, v in state.timing_ms.items():
                        stage_ms.setdefault(k, []).append(v)
            if fh is None:
                summary.lines.append(line)
            else:
                fh.write(json.dumps(line) + "\n")
                fh.flush()
        summary.wall_s = time.perf_counter() - t0
    summary.timing_ms = {k: float(np.median(v)) for k, v in stage_ms.items()}
    return summary


def read_track(path: str | Path) -> list[dict]:
    """The lines of a track-output file; a bad line is a one-line ValueError naming it."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: track file does not exist")
    out = []
    for n, line in enumerate(p.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{p}: line {n}: malformed JSON ({e.msg})") from None
        if not isinstance(obj, dict) or not isinstance(obj.get("frame"), int):
            raise ValueError(f'{p}: line {n}: expected an object with an integer "frame"')
        out.append(obj)
    return out


# --------------------------------------------------------------------------- metrics

def frame_errors(track: dict, truth: dict) -> dict | None:
    """Per-frame errors of one track line against its gt line (None when no hand was found)."""
    if not track.get("hand_found") or track.get("angles_deg") is None:
        return None
    def angles(line, names):
        return np.array([line["angles_deg"].get(n, 0.0) for n in names])

    a, b = angles(track, FINGER_ANGLE_NAMES), angles(truth, FINGER_ANGLE_NAMES)
    # ZYX angles (rx, ry, rz) and (rx + 180, 180 - ry, rz + 180) are one rotation: beyond
    # ry = +-90 deg a tracker and its truth may name it either way; the nearer naming counts
    g = np.asarray(truth["global_rotation_deg"], float)
    rots = [np.asarray(track["global_rotation_deg"], float) - t
            for t in (g, g * [1, -1, 1] + [180.0, 180.0, 180.0])]
    rot = min(((r + 180.0) % 360.0 - 180.0 for r in rots), key=lambda r: np.abs(r).max())
    # the paper's local pose error is over its 21 finger angles; the wrist is reported apart
    out = {"local_deg": float(np.mean(np.abs(a - b))),
           "wrist_deg": np.abs(angles(track, WRIST_ANGLES) - angles(truth, WRIST_ANGLES)).tolist(),
           "global_deg": np.abs(rot).tolist(),
           "palm_mm": float(np.linalg.norm(np.subtract(track["palm_center"], truth["palm_center"])) * 1e3)}
    visible = found = 0
    errs, false = [], 0
    model_errs = []
    for f in FINGERS:
        t, g = track["fingertips"].get(f), truth["fingertips"].get(f)
        e = np.linalg.norm(np.subtract(t, g)) if (t is not None and g is not None) else np.inf
        if g is not None:
            visible += 1
            if e < TIP_RADIUS_M:
                found += 1
                errs.append(e * 1e3)
            elif t is not None:
                false += 1
        elif t is not None:
            false += 1
        mt, mg = track.get("model_fingertips", {}).get(f), truth["model_fingertips"].get(f)
        if mt is not None and mg is not None:
            model_errs.append(np.linalg.norm(np.subtract(mt, mg)) * 1e3)
    out.update(visible=visible, found=found, tip_errors_mm=errs, false_tips=false,
               model_tip_mm=float(np.mean(model_errs)) if model_errs else None)
    return out


def summarize(per_frame: list[dict | None], frames: int) -> dict:
    """The docs/conventions.md metrics over a sequence from :func:`frame_errors` of each frame."""
    ok = [e for e in per_frame if e is not None]
    res = {"frames": frames, "tracked_pct": 100.0 * len(ok) / max(frames, 1)}
    if not ok:
        return res
    g = np.array([e["global_deg"] for e in ok])
    vis = sum(e["visible"] for e in ok)
    errs = [x for e in ok for x in e["tip_errors_mm"]]
    res.update(
        local_pose_error_deg=float(np.mean([e["local_deg"] for e in ok])),
        wrist_error_deg=np.mean([e["wrist_deg"] for e in ok], axis=0).tolist(),
        global_error_deg=g.mean(0).tolist(),
        global_within_3deg_pct=float(100.0 * np.mean(g.max(1) < 3.0)),
        palm_error_mm=float(np.median([e["palm_mm"] for e in ok])),
        fingertips_found_pct=100.0 * sum(e["found"] for e in ok) / max(vis, 1),
        fingertip_error_mm=float(np.mean(errs)) if errs else None,
        false_tips_per_frame=sum(e["false_tips"] for e in ok) / len(ok),
        model_fingertip_error_mm=float(np.mean([e["model_tip_mm"] for e in ok if e["model_tip_mm"] is not None])),
    )
    return res


def evaluate(track: list[dict], truth: list[dict]) -> tuple[dict, list[dict | None]]:
    """Metrics of a track against the gt.jsonl objects of the same recording."""
    by_frame = {t["frame"]: t for t in track}
    per = []
    for g in truth:
        t = by_frame.get(g["frame"])
        per.append(None if t is None else frame_errors(t, g))
    return summarize(per, len(truth)), per


def print_metrics(res: dict, title: str = "") -> None:
    if title:
        print(title)
    if "local_pose_error_deg" not in res:
        print(f"  no frame tracked ({res['frames']} frames)")
        return
    ge = ", ".join(f"{a} {v:.2f}" for a, v in zip(("rx", "ry", "rz"), res["global_error_deg"]))
    tip = res["fingertip_error_mm"]
    print(f"  frames {res['frames']}, hand tracked on {res['tracked_pct']:.1f} %\n"
          f"  local pose error         {res['local_pose_error_deg']:.2f} deg (mean over the 21 angles)\n"
          f"  global rotation error    {ge} deg; all three within 3 deg on {res['global_within_3deg_pct']:.1f} % of frames\n"
          f"  palm centre error        {res['palm_error_mm']:.1f} mm (median)\n"
          f"  fingertips found         {res['fingertips_found_pct']:.1f} % of visible, within 20 mm, "
          f"error {'-' if tip is None else f'{tip:.1f}'} mm, {res['false_tips_per_frame']:.2f} false per frame\n"
          f"  model fingertip error    {res['model_fingertip_error_mm']:.1f} mm")


# --------------------------------------------------------------------------- label-free fit

def fit_of_track(rec_path: str | Path, track: list[dict], hand: str | None = None,
                 progress: Callable[[Iterable], Iterable] | None = None) -> list[dict]:
    """The label-free fit (:mod:`tracker.fit`) of each frame of a track, at the recording's
    own resolution: ``{"frame", "data_to_model_mm", "model_to_data", "ok"}`` per frame.

    The pose and the ``hand_shape`` of each track line are posed on the model; a frame with
    no hand found does not fit.
    """
    from .fit import Fit, FitMeasure, segment_hand
    from .model import HandModel, HandShape, Pose

    rec = RecordingReader(rec_path)
    K = rec.intrinsics
    by_frame = {t["frame"]: t for t in track}
    side = hand or (rec.meta.hand if rec.meta.hand in ("right", "left") else "right")
    measures: dict = {}
    out = []
    frames = range(len(rec))
    for i in (progress(frames) if progress else frames):
        line = by_frame.get(i)
        fit = Fit.none()
        if line is not None and line.get("hand_found") and line.get("angles_deg") is not None:
            shape = HandShape.from_json(line.get("hand_shape"), hand=side)
            if shape not in measures:
                measures[shape] = FitMeasure(HandModel(shape))
            try:
                depth = rec.depth_mm(i)
            except RecordingError:
                depth = None
            if depth is not None:
                fit = measures[shape].measure(Pose.from_json(line), segment_hand(depth, K), K)
        out.append({"frame": i, **fit.to_json()})
    return out


def summarize_fit(per_frame: list[dict]) -> dict:
    """Fit share (%), medians and p90 of both terms over the frames of :func:`fit_of_track`."""
    d = np.array([f["data_to_model_mm"] for f in per_frame], float)
    m = np.array([f["model_to_data"] for f in per_frame], float) * 100.0
    return {"frames": len(per_frame),
            "fit_pct": float(100.0 * np.mean([f["ok"] for f in per_frame])) if per_frame else 0.0,
            "data_to_model_mm": {"median": float(np.median(d)), "p90": float(np.quantile(d, 0.9))},
            "model_to_data_pct": {"median": float(np.median(m)), "p90": float(np.quantile(m, 0.9))}}


def print_fit(res: dict, title: str = "") -> None:
    if title:
        print(title)
    d, m = res["data_to_model_mm"], res["model_to_data_pct"]
    print(f"  frames {res['frames']}: the model explains the depth on {res['fit_pct']:.1f} %\n"
          f"  data to model   median {d['median']:.1f} mm, p90 {d['p90']:.1f} mm (a frame fits under 8 mm)\n"
          f"  model to data   median {m['median']:.1f} %, p90 {m['p90']:.1f} % (a frame fits under 15 %)")


def tips_against_annotations(track: list[dict], annotations: dict, K, radius_px: float = 15.0) -> dict:
    """Annotated fingertips (``annotations.json`` of a real recording: ``frames -> {frame:
    {"fingertips": {finger: [u, v] | null}}}``) found and named right within ``radius_px``:
    by the detected tips (``fingertips_px``) and by the fitted model's (``model_fingertips``,
    projected with the recording's intrinsics ``K``). Also lists the misses."""
    from .camera import project

    by_frame = {t["frame"]: t for t in track}
    out = {"annotated": 0, "detected": 0, "model": 0, "missed": []}
    for key, ann in annotations.get("frames", {}).items():
        line = by_frame.get(int(key))
        for f in FINGERS:
            truth = ann.get("fingertips", {}).get(f)
            if truth is None:
                continue
            out["annotated"] += 1
            det = model = None
            if line is not None and line.get("hand_found"):
                det = (line.get("fingertips_px") or {}).get(f)
                m = (line.get("model_fingertips") or {}).get(f)
                model = None if m is None else project(np.asarray(m, float)[None], K)[0]
            err_d = np.inf if det is None else float(np.hypot(*np.subtract(det, truth)))
            err_m = np.inf if model is None else float(np.hypot(*np.subtract(model, truth)))
            out["detected"] += err_d <= radius_px
            out["model"] += err_m <= radius_px
            if err_m > radius_px:
                out["missed"].append({"frame": int(key), "finger": f,
                                      "model_px": None if model is None else round(err_m, 1)})
    return out


def read_annotations(rec_path: str | Path) -> dict | None:
    """``annotations.json`` of a recording (fingertips marked by eye), or None."""
    p = Path(rec_path) / "annotations.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: malformed JSON ({e.msg})") from None
