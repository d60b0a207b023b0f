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


def _synthetic_frames(scene, K: Intrinsics, name: str, noise: str, frames: int | None, progress):
    """Render sequence ``name`` (with ``noise``) and detect the hand in every frame from the
    second on: yields (i, poses, truth rendering, depth, detection, detection ms)."""
    from .detect import HandDetector
    from .synth import KinectNoise, sequence_poses

    poses = sequence_poses(name)[:frames]
    rng = np.random.default_rng(1)
    det = HandDetector(K)
    it = range(1, len(poses))
    for i in (progress(it, f"{name} ({noise})") if progress else it):
        truth = scene.render(poses[i], with_points=False)
        depth = KinectNoise().apply(truth.depth_mm, rng) if noise == "kinect" else truth.depth_mm
        t = time.perf_counter()
        d = det.detect(depth)
        yield i, poses, truth, depth, d, (time.perf_counter() - t) * 1e3


def bench_parsing(frames: int | None = None, step: int = 1, sequences=None,
                  pictures: str | None = None, progress=None) -> dict:
    """Detection + parsing over the six sequences, clean and noisy (paper section 6, Table 1).

    The reference pose of frame k is the ground truth of frame k - 1 (the paper's phi^(k-1)).
    Every frame is detected (the Kalman filter needs them all); every ``step``-th is parsed.
    """
    from .model import HandModel
    from .parse import MODES, HandParser, labeling_accuracy
    from .render import Renderer
    from .synth import BACKGROUND_MM, SEQUENCES

    K = Intrinsics.kinect_qvga()
    model = HandModel()
    sequences = list(sequences or SEQUENCES)
    rows, examples = [], []
    with Renderer(K, model, background_mm=BACKGROUND_MM) as scene:
        parser = HandParser(K, model)
        for noise in ("kinect", "none"):
            for name in sequences:
                acc = {m: [] for m in MODES}
                found, palm_err, ms = [], [], {"detect": [], "parse": [], **{f"classify_{m}": [] for m in MODES}}
                for i, poses, truth, depth, d, t_det in _synthetic_frames(scene, K, name, noise, frames, progress):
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


FT_VARIANTS = {"paper": {}, "finger-end test": {"finger_end": True},
               "no reweighting": {"reweight": False}, "no k-means": {"cluster": False}}
#: the variant drawn in the pictures: the stage as the tracker runs it
FT_PICTURED = "finger-end test"


def bench_fingertips(frames: int | None = None, step: int = 3, sequences=None,
                     pictures: str | None = None, progress=None) -> dict:
    """Fingertip localization (section 7) over the six sequences, clean and noisy.

    Parsing uses the previous frame's true pose as reference (as in the parsing benchmark);
    a visible true fingertip counts as found when a fingertip of the same name lies within
    20 mm of it; every other reported fingertip is false. Variants switch off the path
    reweighting (the original extrema of [16]) and the K-means (nearest-extremum naming).
    """
    from .camera import project
    from .fingertips import FingertipDetector
    from .model import FINGERS, HandModel
    from .parse import HandParser
    from .render import Renderer
    from .synth import BACKGROUND_MM, SEQUENCES, fingertip_visibility

    K = Intrinsics.kinect_qvga()
    model = HandModel()
    sequences = list(sequences or SEQUENCES)
    ftd = FingertipDetector(model=model)
    rows, examples = [], []
    with Renderer(K, model, background_mm=BACKGROUND_MM) as scene:
        parser = HandParser(K, model)
        for noise in ("kinect", "none"):
            for name in sequences:
                stats = {v: {"visible": 0, "found": 0, "false": 0, "err": [], "ms": []} for v in FT_VARIANTS}
                n_frames = 0
                for i, poses, truth, depth, d, _ in _synthetic_frames(scene, K, name, noise, frames, progress):
                    if i % step:
                        continue
                    n_frames += 1
                    tips = model.forward(poses[i]).fingertips
                    vis = fingertip_visibility(project(tips, K), -tips[:, 2] * 1e3, truth)
                    parsing = parser.parse(d, poses[i - 1], "paper") if d.found else None
                    labels = None if parsing is None else parsing.labels
                    for v, kw in FT_VARIANTS.items():
                        st = stats[v]
                        st["visible"] += int(vis.sum())
                        if labels is None:
                            continue
                        kw = dict(kw)
                        if kw.pop("finger_end", False):     # the reference pose's finger bases
                            kw["bases"] = model.finger_bases(parsing.context.pose)
                        t = time.perf_counter()
                        res = ftd.detect(d, labels, **kw)
                        st["ms"].append((time.perf_counter() - t) * 1e3)
                        for k, f in enumerate(FINGERS):
                            e = np.linalg.norm(res.tips[f].position - tips[k]) if f in res.tips else np.inf
                            if vis[k] and e < 0.02:
                                st["found"] += 1
                                st["err"].append(e * 1e3)
                            elif f in res.tips:
                                st["false"] += 1
                        if v == FT_PICTURED and pictures and noise == "kinect":
                            missed = [f for k, f in enumerate(FINGERS) if vis[k] and not (
                                f in res.tips and np.linalg.norm(res.tips[f].position - tips[k]) < 0.02)]
                            examples.append((name, i, labels, res, project(tips, K), vis, missed))
                row = {"sequence": name, "noise": noise, "frames": n_frames, "variants": {}}
                for v, st in stats.items():
                    row["variants"][v] = {
                        "found_pct": 100.0 * st["found"] / max(st["visible"], 1),
                        "error_mm": float(np.mean(st["err"])) if st["err"] else None,
                        "false_per_frame": st["false"] / max(n_frames, 1),
                        "ms": float(np.median(st["ms"])) if st["ms"] else None}
                rows.append(row)
        parser.close()
    if pictures:
        _fingertip_pictures(Path(pictures), examples)
    return {"benchmark": "fingertips", "machine": _machine(), "step": step, "rows": rows,
            "sequences": sequences}


def _fingertip_pictures(folder: Path, examples) -> None:
    import cv2

    from . import viz
    from .model import FINGERS

    folder.mkdir(parents=True, exist_ok=True)

    def tile(ex, zoom=3):
        """The parsing cropped to the hand and enlarged: tip paths in black, found tips as
        dots, visible true tips as crosses; the caption names the missed fingers."""
        name, i, labels, res, px, vis, missed = ex
        img = np.ascontiguousarray(viz.label_image(labels))
        for f, t in res.tips.items():
            for v, u in t.path:
                img[v, u] = (0, 0, 0)
        vv, uu = np.nonzero(labels)
        cv, cu = (int(vv.mean()), int(uu.mean())) if len(vv) else (labels.shape[0] // 2, labels.shape[1] // 2)
        h = 40                                     # 80 x 80 px around the hand
        pad = np.pad(img, ((h, h), (h, h), (0, 0)), constant_values=255)
        img = cv2.resize(pad[cv:cv + 2 * h, cu:cu + 2 * h], None, fx=zoom, fy=zoom,
                         interpolation=cv2.INTER_NEAREST)
        at = lambda uv: (int((uv[0] - cu + h) * zoom), int((uv[1] - cv + h) * zoom))  # noqa: E731
        for k, f in enumerate(FINGERS):
            if vis[k]:
                cv2.drawMarker(img, at(px[k]), (0, 0, 0), cv2.MARKER_CROSS, 14, 2)
        tips = {f: (None if p is None else at(p)) for f, p in res.pixels_of_tips().items()}
        img = viz.draw_fingertips(img, tips, radius=6)
        text = f"{name} {i}: {len(res.tips)} tips" + (f", missed {' '.join(f[:2] for f in missed)}" if missed else "")
        return viz.caption(img, text)

    by_seq = {}
    for ex in examples:
        by_seq.setdefault(ex[0], []).append(ex)
    tiles = [tile(exs[len(exs) // 3]) for exs in by_seq.values()]
    if tiles:
        viz.save_png(folder / "fingertips_examples.png", viz.grid(tiles, columns=3))
    for seq in ("grasp", "grasp-rotation"):
        fails = [ex for ex in by_seq.get(seq, []) if ex[6]]       # a visible tip missed
        if fails:
            pick = [fails[int(j)] for j in np.linspace(0, len(fails) - 1, min(8, len(fails)))]
            viz.save_png(folder / f"fingertips_failures_{seq}.png", viz.grid([tile(e) for e in pick], columns=4))


def print_fingertips(res: dict) -> None:
    print(f"fingertip benchmark: visible true fingertips found with the right name within 20 mm, "
          f"every {res['step']}. frame")
    print(f"  {'sequence':<15}{'noise':<8}{'variant':<16}{'found %':>8}{'err mm':>8}{'false/fr':>9}{'ms':>7}")
    for r in res["rows"]:
        for v, s in r["variants"].items():
            err = f"{s['error_mm']:.1f}" if s["error_mm"] is not None else "-"
            ms = f"{s['ms']:.1f}" if s["ms"] is not None else "-"
            print(f"  {r['sequence']:<15}{r['noise']:<8}{v:<16}{s['found_pct']:>8.1f}{err:>8}"
                  f"{s['false_per_frame']:>9.2f}{ms:>7}")


BENCHES = {"render": (bench_render, print_render), "parsing": (bench_parsing, print_parsing),
           "fingertips": (bench_fingertips, print_fingertips)}


def run(name: str, json_path: str | None = None, **kw) -> dict:
    if name == "tracker":
        from .bench_tracker import bench_tracker, print_tracker

        fn, show = bench_tracker, print_tracker
    elif name == "real":
        from .bench_real import bench_real, print_real

        fn, show = bench_real, print_real
    elif name == "variation":
        from .bench_variation import bench_variation, print_variation

        fn, show = bench_variation, print_variation
    elif name == "motions":
        from .bench_motions import bench_motions, print_motions

        fn, show = bench_motions, print_motions
    else:
        fn, show = BENCHES[name]
    res = fn(**kw)
    show(res)
    if json_path:
        Path(json_path).write_text(json.dumps(res, indent=2) + "\n")
    return res
