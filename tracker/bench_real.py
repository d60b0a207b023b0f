"""The real recordings, without ground truth: ``python -m tracker bench real``.

Each recording of ``assets/real`` is tracked from its first frame and scored by the label-free
fit (:mod:`tracker.fit`: does the posed model explain the depth?) and, where the recording
has fingertips marked by eye (``annotations.json``), by the share of them that the tracker's
detected tips and its fitted model's tips find and name right within 15 px. Pictures show the
model over the depth, frame by frame.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

REAL_DIR = Path(__file__).resolve().parents[1] / "assets" / "real"
TIP_RADIUS_PX = 15.0


def fit_pictures(rec_path: str | Path, track: list[dict], out: str | Path, frames=None,
                 columns: int = 4, size: int = 300) -> Path:
    """A sheet of the fitted model over the depth (:func:`tracker.viz.fit_picture`), one tile
    per frame of ``track`` (or of ``frames``), with the frame's fit; annotated fingertips are
    white rings, the model's tips dots in their finger's colour."""
    import cv2

    from . import viz
    from .camera import project
    from .evaluate import fit_of_track, read_annotations
    from .fit import segment_hand
    from .io import RecordingReader
    from .model import HandModel, HandShape, Pose
    from .render import Renderer

    rec = RecordingReader(rec_path)
    K = rec.intrinsics
    side = rec.meta.hand if rec.meta.hand in ("right", "left") else "right"
    fits = {f["frame"]: f for f in fit_of_track(rec_path, track)}
    ann = (read_annotations(rec_path) or {}).get("frames", {})
    tiles = []
    with Renderer(K, HandModel(HandShape(hand=side))) as r:
        for line in track:
            i = line["frame"]
            if frames is not None and i not in frames:
                continue
            depth = rec.depth_mm(i)
            labels = np.zeros(depth.shape, np.uint8)
            if line.get("hand_found") and line.get("angles_deg") is not None:
                shape = HandShape.from_json(line.get("hand_shape"), hand=side)
                if shape != r.model.shape:
                    r.set_model(HandModel(shape))
                labels = r.render(Pose.from_json(line), with_points=False).labels
            pic = viz.fit_picture(depth, segment_hand(depth, K).mask, labels, crop=None)
            for t in (ann.get(str(i), {}).get("fingertips") or {}).values():
                if t is not None:
                    cv2.circle(pic, (int(round(t[0])), int(round(t[1]))), 6, (255, 255, 255), 1, cv2.LINE_AA)
            if labels.any():
                tips = {f: project(np.asarray(p, float)[None], K)[0]
                        for f, p in line["model_fingertips"].items() if p is not None}
                pic = viz.draw_fingertips(pic, tips, radius=3)
            ys, xs = np.nonzero(labels | segment_hand(depth, K).mask) if labels.any() else \
                np.nonzero(segment_hand(depth, K).mask)
            if len(ys):
                pic = pic[max(0, ys.min() - 20):ys.max() + 20, max(0, xs.min() - 20):xs.max() + 20]
            f = fits[i]
            tiles.append(viz.fit_tile(pic, size, f"{i}: {f['data_to_model_mm']:.1f} mm, "
                                                 f"{100 * f['model_to_data']:.0f} % "
                                                 f"{'fits' if f['ok'] else 'NO FIT'}"))
    out = Path(out)
    viz.save_png(out, viz.grid(tiles, columns) if tiles else np.full((10, 10, 3), 255, np.uint8))
    return out


def recordings(folder: str | Path = REAL_DIR) -> list[Path]:
    """The recording folders (with a meta.json) in ``folder``."""
    return sorted(p for p in Path(folder).iterdir() if (p / "meta.json").is_file())


def held_still(rec_path: str | Path, repeats: int = 30, shift_px: int = 0, last: int = 10,
               frames=None, tracker_kw: dict | None = None) -> dict:
    """Each annotated frame of a recording (or those of ``frames``) shown ``repeats`` times
    at 30 fps, as a hand held still (``shift_px`` > 0: moved sideways that many pixels a
    frame): the share of its annotated tips that the fitted model finds and names right
    within TIP_RADIUS_PX on the first frame (a start) and over the ``last`` frames (tracked),
    and the restarts after the first. The recordings' frames are far apart in time (each is
    a start), so this is the only look at the tracked frames of a real hand they allow."""
    from .evaluate import read_annotations
    from .io import RecordingReader
    from .pipeline import Tracker

    rec = RecordingReader(rec_path)
    side = rec.meta.hand if rec.meta.hand in ("right", "left") else "right"
    first, kept, restarts, n = [], [], 0, 0
    annotated = (read_annotations(rec_path) or {}).get("frames", {})
    for key, ann in sorted(annotated.items(), key=lambda kv: int(kv[0])):
        truth = {f: t for f, t in (ann.get("fingertips") or {}).items() if t is not None}
        if not truth or (frames is not None and int(key) not in frames):
            continue
        depth = rec.depth_mm(int(key))
        n += 1
        with Tracker(rec.intrinsics, hand=side, fps=30, **(tracker_kw or {})) as tr:
            for i in range(repeats):
                s = tr.update(np.roll(depth, shift_px * i, axis=1), t=i / 30)
                restarts += i > 0 and bool(s.initialized)
                tips = tr.model_fingertips_px(s)
                ok = [tips.get(f) is not None and
                      np.hypot(*(tips[f] - np.add(t, [shift_px * i, 0]))) <= TIP_RADIUS_PX
                      for f, t in truth.items()]
                (first if i == 0 else kept if i >= repeats - last else []).extend(ok)
    return {"frames": n, "first_pct": 100 * float(np.mean(first)) if first else float("nan"),
            "last_pct": 100 * float(np.mean(kept)) if kept else float("nan"), "restarts": restarts}


def bench_real(recs=None, pictures: str | None = None, progress=None, tracker_kw: dict | None = None) -> dict:
    """Track each real recording; its label-free fit, and its annotated tips found."""
    from .evaluate import (fit_of_track, read_annotations, summarize_fit, tips_against_annotations,
                           track_recording)
    from .io import RecordingReader

    rows = []
    for rec in (recs or recordings()):
        rec = Path(rec)
        t0 = time.perf_counter()
        summ = track_recording(rec, None, tracker_kw=tracker_kw,
                               progress=(lambda it: progress(it, rec.name)) if progress else None)
        wall = time.perf_counter() - t0
        row = {"recording": rec.name, **summarize_fit(fit_of_track(rec, summ.lines)),
               "ms": summ.timing_ms, "wall_s": wall,
               "hand_shape": next((ln["hand_shape"] for ln in reversed(summ.lines) if "hand_shape" in ln), None)}
        ann = read_annotations(rec)
        if ann is not None:
            row["tips"] = tips_against_annotations(summ.lines, ann, RecordingReader(rec).intrinsics,
                                                   TIP_RADIUS_PX)
            row["held"] = {"still": held_still(rec, tracker_kw=tracker_kw),
                           "sliding": held_still(rec, shift_px=1, tracker_kw=tracker_kw)}
        if pictures:
            Path(pictures).mkdir(parents=True, exist_ok=True)
            fit_pictures(rec, summ.lines, Path(pictures) / f"fit_{rec.name}.png")
        rows.append(row)
    return {"benchmark": "real", "rows": rows}


def print_real(res: dict) -> None:
    print("real recordings, label-free: does the fitted model explain the depth? "
          "(a frame fits when data to model < 8 mm and model to data < 15 %)")
    print(f"  {'recording':<20}{'frames':>7}{'fit':>8}{'d2m med':>9}{'d2m p90':>9}"
          f"{'m2d med':>9}{'m2d p90':>9}{'tips: detected':>16}{'model':>8}{'scale':>7}")
    for r in res["rows"]:
        t = r.get("tips")
        tips = (f"{t['detected']}/{t['annotated']}", f"{t['model']}/{t['annotated']}") if t else ("-", "-")
        d, m = r["data_to_model_mm"], r["model_to_data_pct"]
        sc = r["hand_shape"]["scale"] if r.get("hand_shape") else float("nan")
        print(f"  {r['recording']:<20}{r['frames']:>7}{r['fit_pct']:>7.1f}%{d['median']:>8.1f} "
              f"{d['p90']:>8.1f} {m['median']:>7.1f}% {m['p90']:>7.1f}%{tips[0]:>16}{tips[1]:>8}{sc:>7.3f}")
    print(f"  tips: annotated fingertips found and named right within {TIP_RADIUS_PX:.0f} px, "
          "by the detected tips and by the fitted model's")
    held = [r for r in res["rows"] if r.get("held")]
    if held:
        print("each annotated frame held 30 frames at 30 fps (still, and sliding 1 px a frame): "
              "tips on the model within 15 px")
        print(f"  {'recording':<20}{'frames':>7}{'first':>8}{'still, last 10':>16}{'sliding, last 10':>18}"
              f"{'restarts':>10}")
        for r in held:
            a, b = r["held"]["still"], r["held"]["sliding"]
            print(f"  {r['recording']:<20}{a['frames']:>7}{a['first_pct']:>7.0f}%{a['last_pct']:>15.0f}%"
                  f"{b['last_pct']:>17.0f}%{a['restarts'] + b['restarts']:>10}")
