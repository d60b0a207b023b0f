"""Benchmarks: ``python -m tracker bench NAME`` (speed is measured here, never in unit tests)."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np

from .camera import Intrinsics


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "min_ms": float(a.min()), "frames": int(a.size)}


def bench_render(frames: int = 300, width: int = 320, height: int = 240) -> dict:
    """Time the renderer on the poses of the ``grasp-rotation`` sequence (reused renderer)."""
    from .render import Renderer
    from .synth import sequence_poses

    K = Intrinsics.kinect_qvga().scaled(width, height)
    poses = sequence_poses("grasp-rotation")
    poses = [poses[i % len(poses)] for i in range(frames)]
    out = {}
    with Renderer(K) as r:
        for p in poses[:10]:       # warm-up: shader compilation, first buffers
            r.render(p)
        for key, with_points in (("depth+labels", False), ("depth+labels+points", True)):
            ms = []
            for p in poses:
                t = time.perf_counter()
                r.render(p, with_points=with_points)
                ms.append((time.perf_counter() - t) * 1e3)
            out[key] = _stats(ms)
    return {"benchmark": "render", "resolution": [width, height], "machine": _machine(),
            "results": out}


def _machine() -> dict:
    import os

    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version(),
            "opengl_platform": os.environ.get("PYOPENGL_PLATFORM")}


def print_render(res: dict) -> None:
    w, h = res["resolution"]
    print(f"render benchmark, {w} x {h}, {res['machine']['cores']} cores, "
          f"OpenGL platform {res['machine']['opengl_platform']}")
    print(f"  {'output':<22}{'median ms':>10}{'p90 ms':>9}{'frames':>8}")
    for k, s in res["results"].items():
        print(f"  {k:<22}{s['median_ms']:>10.2f}{s['p90_ms']:>9.2f}{s['frames']:>8d}")
    print("  target: < 15 ms median for depth + labels (issue 2)")


# the paper's Table 1 (labeling accuracy, %), sequences 1 to 6
PAPER_TABLE1 = {"paper": [71.2, 81.5, 77.6, 79.5, 86.9, 67.6], "no-df": [70.2, 78.6, 77.1, 77.9, 86.3, 67.5]}


def bench_parsing(frames: int | None = None, step: int = 1, sequences=None,
                  pictures: str | None = None, progress=None) -> dict:
    """Detection + parsing over the six sequences, clean and noisy (paper section 6, Table 1).

    The reference pose of frame k is the ground truth of frame k - 1 (the paper's phi^(k-1)).
    Every frame is detected (the Kalman filter needs them all); every ``step``-th is parsed.
    """
    from .detect import HandDetector
    from .model import HandModel
    from .parse import MODES, HandParser, labeling_accuracy
    from .render import Renderer
    from .synth import BACKGROUND_MM, SEQUENCES, KinectNoise, sequence_poses

    K = Intrinsics.kinect_qvga()
    model = HandModel()
    sequences = list(sequences or SEQUENCES)
    rows, examples = [], []
    with Renderer(K, model, background_mm=BACKGROUND_MM) as scene:
        parser = HandParser(K, model)
        for noise in ("kinect", "none"):
            for name in sequences:
                poses = sequence_poses(name)[:frames]
                rng = np.random.default_rng(1)
                det = HandDetector(K)
                acc = {m: [] for m in MODES}
                found, palm_err, ms = [], [], {"detect": [], "parse": [], **{f"classify_{m}": [] for m in MODES}}
                it = range(1, len(poses))
                for i in (progress(it, f"{name} ({noise})") if progress else it):
                    truth = scene.render(poses[i], with_points=False)
                    depth = KinectNoise().apply(truth.depth_mm, rng) if noise == "kinect" else truth.depth_mm
                    t = time.perf_counter()
                    d = det.detect(depth)
                    t_det = (time.perf_counter() - t) * 1e3
                    ms["detect"].append(t_det)
                    # detected: found, and the hand region is the hand (covers 80 % of its
                    # pixels with a reading, and 80 % of the region is hand or forearm)
                    hand = (truth.labels >= 1) & (truth.labels <= 6) & (depth > 0)
                    ok = d.found and (d.mask & hand).sum() >= 0.8 * hand.sum() and \
                        (d.mask & (truth.labels > 0)).sum() >= 0.8 * d.mask.sum()
                    found.append(ok)
                    if d.found:
                        palm_err.append(np.linalg.norm(d.palm_center - poses[i].palm_center) * 1e3)
                    if i % step:
                        continue
                    if not d.found:
                        for m in MODES:
                            acc[m].append(0.0)
                        continue
                    t = time.perf_counter()
                    ctx = parser.prepare(d, poses[i - 1])
                    ms["parse"].append((time.perf_counter() - t) * 1e3)
                    results = {}
                    for m in MODES:
                        results[m] = parser.classify(ctx, m)
                        acc[m].append(labeling_accuracy(results[m].labels, truth.labels, depth))
                        ms[f"classify_{m}"].append(ctx.timing[f"classify_{m}"])
                    if pictures and noise == "kinect" and i == (len(poses) * 2) // 5 // step * step:
                        examples.append((name, i, depth, truth.labels, results))
                row = {"sequence": name, "noise": noise, "frames": len(acc["paper"]),
                       "accuracy": {m: 100.0 * float(np.mean(a)) for m, a in acc.items()},
                       "detection_rate": 100.0 * float(np.mean(found)),
                       "palm_error_mm": {"median": float(np.median(palm_err)) if palm_err else None,
                                         "p90": float(np.percentile(palm_err, 90)) if palm_err else None},
                       "ms": {k: float(np.median(v)) for k, v in ms.items() if v}}
                row["ms"]["detect+parse (paper)"] = row["ms"]["detect"] + row["ms"]["parse"] + \
                    row["ms"]["classify_paper"]
                rows.append(row)
        parser.close()
    if pictures:
        _parsing_pictures(Path(pictures), examples)
    return {"benchmark": "parsing", "machine": _machine(), "step": step, "rows": rows,
            "paper_table1": PAPER_TABLE1, "sequences": sequences}


def _parsing_pictures(folder: Path, examples) -> None:
    from . import viz

    folder.mkdir(parents=True, exist_ok=True)
    tiles = []
    for name, i, depth, truth, results in examples:
        row = [viz.caption(viz.depth_image(depth), f"{name} {i}: depth (noisy)"),
               viz.caption(viz.label_image(truth), "truth")]
        for m, p in results.items():
            row.append(viz.caption(viz.label_image(p.labels), f"{m}"))
        viz.save_png(folder / f"parsing_{name}.png", np.hstack(row))
        tiles += row
    if tiles:
        viz.save_png(folder / "parsing_examples.png", viz.grid(tiles, columns=5))


def print_parsing(res: dict) -> None:
    seqs = res["sequences"]
    from .synth import SEQUENCES

    idx = [SEQUENCES.index(s) for s in seqs]
    print(f"parsing benchmark: labeling accuracy (%) with the previous frame's true pose as "
          f"reference, every {res['step']}. frame")
    head = f"  {'':<24}" + "".join(f"{s[:13]:>14}" for s in seqs)
    print(head)
    for noise in ("kinect", "none"):
        rows = [r for r in res["rows"] if r["noise"] == noise]
        for m, label in (("paper", "with D_F"), ("no-df", "without D_F"), ("ours", "ours")):
            print(f"  {label + (', noisy' if noise == 'kinect' else ', clean'):<24}" +
                  "".join(f"{r['accuracy'][m]:>14.1f}" for r in rows))
        print(f"  {'hand detected %':<24}" + "".join(f"{r['detection_rate']:>14.1f}" for r in rows))
        print(f"  {'palm error mm (median)':<24}" + "".join(f"{r['palm_error_mm']['median']:>14.1f}" for r in rows))
    for m, label in (("paper", "with D_F"), ("no-df", "without D_F")):
        print(f"  {'Table 1, ' + label:<24}" + "".join(f"{res['paper_table1'][m][i]:>14.1f}" for i in idx))
    noisy = [r for r in res["rows"] if r["noise"] == "kinect"]
    keys = ["detect", "parse", "classify_paper", "classify_no-df", "classify_ours", "detect+parse (paper)"]
    print("  median ms per frame (noisy): " + ", ".join(
        f"{k} {np.median([r['ms'][k] for r in noisy]):.1f}" for k in keys))


BENCHES = {"render": (bench_render, print_render), "parsing": (bench_parsing, print_parsing)}


def run(name: str, json_path: str | None = None, **kw) -> dict:
    fn, show = BENCHES[name]
    res = fn(**kw)
    show(res)
    if json_path:
        Path(json_path).write_text(json.dumps(res, indent=2) + "\n")
    return res
