"""The whole-tracker benchmark (paper section 9): ``python -m tracker bench``.

Each of the six synthetic sequences is rendered (clean and with the Kinect noise model) and
tracked from its first frame by a fresh :class:`~tracker.pipeline.Tracker` that never sees the
ground truth. Reported beside the paper's figures: local pose error (Fig. 6), global rotation
error per axis (Fig. 7), detected and model fingertip errors, labeling accuracy, and frames per
second with the per-stage breakdown.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .camera import Intrinsics, project

#: the paper's Fig. 6 local pose errors (degrees), sequences 1 to 6
PAPER_LOCAL_DEG = [10.58, 2.28, 4.04, 3.93, 2.21, 9.42]
PAPER_FPS = 5.0


def bench_tracker(frames: int | None = None, sequences=None, noises=None, plots: str | None = None,
                  progress=None, tracker_kw: dict | None = None, real: bool = True) -> dict:
    """The six sequences, clean and noisy (``noises``), each tracked by a fresh tracker; and,
    with ``real``, the label-free table of the real recordings (tracker.bench_real)."""
    from .evaluate import frame_errors, summarize
    from .fit import FitMeasure, segment_hand
    from .model import HandModel
    from .parse import labeling_accuracy
    from .pipeline import Tracker
    from .render import Renderer
    from .synth import BACKGROUND_MM, SEQUENCES, KinectNoise, ground_truth, sequence_poses

    K = Intrinsics.kinect_qvga()
    model = HandModel()
    sequences = list(sequences or SEQUENCES)
    noises = list(noises or ("kinect", "none"))
    rows, curves, strips = [], {}, {}
    with Renderer(K, model, background_mm=BACKGROUND_MM) as scene:
        for noise in noises:
            for name in sequences:
                poses = sequence_poses(name)[:frames]
                rng = np.random.default_rng(1)
                per, acc, ms, wall, fits = [], [], [], [], []
                measures = {}
                strip_at = set(np.linspace(0, len(poses) - 1, 6).round().astype(int).tolist())
                strip = []
                with Tracker(K, **(tracker_kw or {})) as tracker:
                    it = range(len(poses))
                    for i in (progress(it, f"{name} ({noise})") if progress else it):
                        truth = scene.render(poses[i], with_points=False)
                        depth = KinectNoise().apply(truth.depth_mm, rng) if noise == "kinect" else truth.depth_mm
                        t0 = time.perf_counter()
                        state = tracker.update(depth)
                        wall.append((time.perf_counter() - t0) * 1e3)
                        gt = ground_truth(i, i / 30.0, poses[i], model, truth, K)
                        line = state.to_json()
                        per.append(frame_errors(line, gt))
                        # the label-free fit, as eval measures it on a recording
                        shape = tracker.model.shape
                        if shape not in measures:
                            measures[shape] = FitMeasure(tracker.model)
                        fits.append(measures[shape].measure(state.pose if state.hand_found else None,
                                                            segment_hand(depth, K), K).ok)
                        if state.hand_found:
                            ms.append(state.timing_ms)
                            acc.append(labeling_accuracy(state.labels, truth.labels, depth))
                        else:
                            acc.append(0.0)
                        if plots and noise == "kinect" and i in strip_at:
                            strip.append((i, depth, state))
                row = {"sequence": name, "noise": noise, **summarize(per, len(poses)),
                       "labeling_accuracy_pct": 100.0 * float(np.mean(acc)),
                       "fit_pct": 100.0 * float(np.mean(fits)),
                       "ms": {k: float(np.median([m[k] for m in ms])) for k in (ms[0] if ms else {})},
                       "fps": 1e3 / float(np.median(wall))}
                rows.append(row)
                if noise == "kinect":
                    curves[name] = per
                    strips[name] = strip
    res = {"benchmark": "tracker", "rows": rows, "sequences": sequences, "noises": noises,
           "paper": {"local_pose_error_deg": PAPER_LOCAL_DEG, "fps": PAPER_FPS}}
    from .bench import _machine

    res["machine"] = _machine()
    if plots:
        _plots(Path(plots), curves, strips, model, K, sequences)
    if real:
        from .bench_real import bench_real

        res["real"] = bench_real(pictures=plots, tracker_kw=tracker_kw,
                                 progress=progress)
    return res


def _plots(folder: Path, curves: dict, strips: dict, model, K: Intrinsics, sequences) -> None:
    from . import viz
    from .synth import SEQUENCES

    folder.mkdir(parents=True, exist_ok=True)
    tiles = []
    for name, per in curves.items():
        k = SEQUENCES.index(name)
        local = np.array([np.nan if e is None else e["local_deg"] for e in per])
        tiles.append(viz.line_plot({"ours": local}, f"seq. {k + 1} {name}: local pose error", "degrees",
                                   hline=PAPER_LOCAL_DEG[k], hline_label=f"paper mean {PAPER_LOCAL_DEG[k]}"))
    if tiles:
        viz.save_png(folder / "local_pose_error.png", viz.grid(tiles, columns=2))   # like Fig. 6
    tiles = []
    for name in ("rotation", "grasp-rotation"):
        if name not in curves:
            continue
        g = np.array([[np.nan] * 3 if e is None else e["global_deg"] for e in curves[name]])
        tiles.append(viz.line_plot({"rx": g[:, 0], "ry": g[:, 1], "rz": g[:, 2]},
                                   f"seq. {SEQUENCES.index(name) + 1} {name}: global rotation error",
                                   "degrees", hline=3.0, hline_label="3 deg"))
    if tiles:
        viz.save_png(folder / "global_rotation_error.png", viz.grid(tiles, columns=1))   # like Fig. 7
    rows = []
    for name, strip in strips.items():
        row = []
        for i, depth, state in strip:
            pic = viz.depth_image(depth)
            if state.hand_found:
                pic = viz.draw_skeleton(pic, project(model.forward(state.pose).joints, K))
            row.append(viz.caption(pic, f"{name} {i}" + ("" if state.hand_found else " (no hand)")))
        if row:
            rows.append(np.hstack(row))
    if rows:
        viz.save_png(folder / "tracking_strip.png", np.vstack(rows))


def print_tracker(res: dict) -> None:
    from .synth import SEQUENCES

    seqs = res["sequences"]
    idx = [SEQUENCES.index(s) for s in seqs]
    print("tracker benchmark: the whole tracker from the first frame, no ground truth used")
    print(f"  {'':<30}" + "".join(f"{s[:13]:>14}" for s in seqs))
    print(f"  {'paper, local pose error deg':<30}" + "".join(f"{PAPER_LOCAL_DEG[i]:>14.2f}" for i in idx))

    def line(label, rows, fn):
        cells = []
        for r in rows:
            try:
                cells.append(fn(r))
            except (KeyError, TypeError):
                cells.append("-")
        print(f"  {label:<30}" + "".join(f"{c:>14}" for c in cells))

    for noise in res["noises"]:
        rows = [r for r in res["rows"] if r["noise"] == noise]
        tag = "noisy" if noise == "kinect" else "clean"
        print(f"  -- {tag}")
        line("local pose error deg", rows, lambda r: f"{r['local_pose_error_deg']:.2f}")
        line("global error rx/ry/rz deg", rows, lambda r: "/".join(f"{x:.1f}" for x in r["global_error_deg"]))
        line("global within 3 deg %", rows, lambda r: f"{r['global_within_3deg_pct']:.1f}")
        line("wrist flex/dev error deg", rows, lambda r: "/".join(f"{x:.1f}" for x in r["wrist_error_deg"]))
        line("tips found % (20 mm)", rows, lambda r: f"{r['fingertips_found_pct']:.1f}")
        line("detected tip error mm", rows, lambda r: f"{r['fingertip_error_mm']:.1f}")
        line("model tip error mm", rows, lambda r: f"{r['model_fingertip_error_mm']:.1f}")
        line("labeling accuracy %", rows, lambda r: f"{r['labeling_accuracy_pct']:.1f}")
        line("label-free fit %", rows, lambda r: f"{r['fit_pct']:.1f}")
        line("hand tracked %", rows, lambda r: f"{r['tracked_pct']:.1f}")
        line("frames per second", rows, lambda r: f"{r['fps']:.1f}")
        for k in ("clean", "detect", "parse", "fingertips", "pose", "refine", "fit", "shape", "total"):
            line(f"  {k} ms (median)", rows, lambda r, k=k: f"{r['ms'].get(k, float('nan')):.1f}")
    print(f"  paper: about {PAPER_FPS:g} frames per second (C++, Intel i5 750)")
    if "real" in res:
        from .bench_real import print_real

        print_real(res["real"])
