"""Regenerate the pictures under docs/: the hand model, the sequences, the SR305 frames.

    .venv/bin/python scripts/make_docs_pictures.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tracker import viz  # noqa: E402
from tracker.camera import Intrinsics  # noqa: E402
from tracker.model import ANGLE_INDEX, HandModel, HandShape, Pose, apply_coupling  # noqa: E402
from tracker.render import Renderer  # noqa: E402
from tracker.synth import BACKGROUND_MM, SEQUENCES, KinectNoise, sequence_poses  # noqa: E402


def pose(rot=(0, 0, 0), center=(0, -0.01, -0.5), **deg) -> Pose:
    p = Pose(palm_center=center, rotation=np.radians(rot))
    for k, v in deg.items():
        p.angles[ANGLE_INDEX[k]] = np.radians(v)
    p.angles = apply_coupling(p.angles)
    return p


def hand_model_picture(out: Path) -> None:
    K = Intrinsics(500, 500, 199.5, 199.5, 400, 400)
    fist = {f"{f}_{j}": v for f in ("index", "middle", "ring", "pinky")
            for j, v in (("mcp_flex", 80), ("pip_flex", 95))}
    poses = [
        ("open, palm to camera", pose()),
        ("spread", pose(index_mcp_abd=15, ring_mcp_abd=-10, pinky_mcp_abd=-20, thumb_cmc_abd=40)),
        ("fist", pose(thumb_cmc_flex=38, thumb_cmc_abd=12, thumb_mcp_flex=45, **fist)),
        ("pointing, rotated", pose(rot=(10, -35, 20), **{k: v for k, v in fist.items()
                                                         if not k.startswith("index")},
                                   thumb_cmc_flex=30, thumb_mcp_flex=40)),
        ("side view, fingers bent", pose(rot=(0, 80, 0), index_mcp_flex=30, middle_mcp_flex=45,
                                         middle_pip_flex=30, ring_mcp_flex=60, ring_pip_flex=60,
                                         pinky_mcp_flex=75, pinky_pip_flex=90)),
    ]
    tiles = []
    for hand in ("right", "left"):
        with Renderer(K, HandModel(HandShape(hand=hand))) as r:
            for name, p in poses:
                tiles.append(viz.caption(r.render_shaded(p, supersample=3), f"{hand}: {name}"))
    viz.save_png(out, viz.grid(tiles, columns=len(poses)))


def sequences_picture(out: Path) -> None:
    K = Intrinsics.kinect_qvga()
    rng = np.random.default_rng(0)
    tiles = []
    with Renderer(K, background_mm=BACKGROUND_MM) as r:
        for name in SEQUENCES:
            poses = sequence_poses(name)
            # a frame of the middle third where the hand is most articulated
            third = len(poses) // 3
            i = third + int(np.argmax([np.abs(q.angles).sum() for q in poses[third:2 * third]]))
            p = poses[i]
            rr = r.render(p, with_points=False)
            noisy = KinectNoise().apply(rr.depth_mm, rng)
            tiles += [viz.caption(viz.label_image(rr.labels), f"{name}: labels"),
                      viz.caption(viz.depth_image(rr.depth_mm), f"{name}: clean depth"),
                      viz.caption(viz.depth_image(noisy), f"{name}: kinect noise")]
    viz.save_png(out, viz.grid(tiles, columns=6))


def sr305_detection_picture(out: Path) -> None:
    """The detector on the 8 real SR305 frames: hand region, palm circle, forearm cut."""
    import cv2

    from tracker.detect import detect
    from tracker.io import RecordingReader

    rec = RecordingReader(ROOT / "assets" / "real" / "sr305-open-hand")
    tiles = []
    for i in range(len(rec)):
        d = rec.depth_mm(i)
        det = detect(d, rec.intrinsics)
        img = np.ascontiguousarray(viz.depth_image(d, span_mm=350))
        if det.found:
            rest = det.object_mask & ~det.mask
            img[rest] = (img[rest] * 0.35).astype(np.uint8)
            contours, _ = cv2.findContours(det.mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                           cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, contours, -1, (255, 255, 255), 2, cv2.LINE_AA)
            c = tuple(int(round(x)) for x in det.palm_px)
            cv2.circle(img, c, int(det.palm_radius_px), (40, 220, 40), 2, cv2.LINE_AA)
            cv2.circle(img, c, 3, (40, 220, 40), -1)
            if det.forearm_dir is not None:
                f = det.forearm_dir
                p = det.palm_px + f * det.palm_radius_px * 1.3
                n = np.array([-f[1], f[0]]) * det.palm_radius_px * 1.4
                a, b = (tuple(int(x) for x in p + s * n) for s in (-1, 1))
                cv2.line(img, a, b, (255, 0, 255), 2, cv2.LINE_AA)
            text = f"frame {i}: palm r = {det.palm_radius_m * 1e3:.0f} mm at {det.palm_surface[2] * -1e3:.0f} mm"
        else:
            text = f"frame {i}: no hand ({det.reason})"
        tiles.append(viz.caption(cv2.resize(img, (480, 360), interpolation=cv2.INTER_AREA), text))
    viz.save_png(out, viz.grid(tiles, columns=4))


def sr305_fit_pictures(docs: Path) -> list[Path]:
    """The tracker on each real recording of assets/real, frame by frame: the fitted model
    over the depth (tracker.bench_real.fit_pictures), annotated tips as white rings."""
    from tracker.bench_real import fit_pictures, recordings
    from tracker.evaluate import track_recording

    return [fit_pictures(rec, track_recording(rec, None).lines, docs / f"fit_{rec.name}.png")
            for rec in recordings()]


def variation_fit_picture(out: Path, frames: int = 45) -> None:
    """The model over the depth on hands the six sequences do not hold (the quick cells of
    bench variation: smaller and larger, finger lengths, left, a bent wrist, a tilted palm,
    the ToF and SR305 noise models), the last of ``frames`` frames tracked from frame 0."""
    from tracker import bench_variation as bv

    tiles = []
    for cell in bv.QUICK:
        if cell.kind in ("nominal", "build"):       # (the builds: builds_fit_picture)
            continue
        pic, s, _ = _tracked_fit(cell, frames)
        tiles.append(viz.fit_tile(pic, 260, f"{cell.sequence}, {cell.label}: scale {s.shape.scale:.2f}"))
    viz.save_png(out, viz.grid(tiles, columns=4))


def _tracked_fit(cell, frames: int, background_mm: float | None = None, config=None, curve: bool = False):
    """Track a variation or motion cell's first ``frames`` frames from frame 0 with a fresh
    tracker (of ``config``, default the default); the last frame's fit picture, its state and
    its local pose error (deg), and with ``curve`` every frame's local error too."""
    from tracker.evaluate import frame_errors
    from tracker.fit import segment_hand
    from tracker.model import HandModel
    from tracker.noise import noise_model
    from tracker.pipeline import Tracker
    from tracker.render import Renderer
    from tracker.synth import BACKGROUND_MM, FPS, ground_truth

    sensor = noise_model(cell.noise)
    K = sensor.camera
    model = HandModel(cell.shape, cell.table)
    rng = np.random.default_rng(1)
    with Renderer(K, model, background_mm=background_mm or BACKGROUND_MM) as scene, \
            Tracker(K, hand=cell.hand, **({"config": config} if config else {})) as tr:
        per = []
        for i, p in enumerate(cell.poses(frames)):
            r = scene.render(p, with_points=False)
            depth = sensor.apply(r.depth_mm, rng)
            s = tr.update(depth, t=i / FPS)
            if curve or i == frames - 1:
                e = frame_errors(s.to_json(), ground_truth(i, i / FPS, p, model, r, K))
                per.append(np.nan if e is None else e["local_deg"])
        with Renderer(K, tr.model) as show:
            labels = show.render(s.pose, with_points=False).labels
    pic = viz.fit_picture(depth, segment_hand(depth, K).mask, labels)
    return (pic, s, per[-1], np.array(per)) if curve else (pic, s, per[-1])


def builds_fit_picture(out: Path, frames: int = 150) -> None:
    """Hands of another build than the model's (bench variation's build cells) tracked from
    frame 0 by the default tracker (size and finger lengths estimated) and with the build
    estimated too (ShapeConfig.estimate_thickness, _palm_width): the last frame's fit, and the
    local pose error of every frame."""
    from tracker.bench_variation import Cell
    from tracker.config import TrackerConfig

    on = TrackerConfig().estimating_build()
    rows = []
    for cell in (Cell("grasp", "build", finger_radii=0.85), Cell("abduction", "build", palm_width=1.12)):
        tiles, curves = [], {}
        for config, how in ((None, "default"), (on, "build estimated")):
            pic, s, err, per = _tracked_fit(cell, frames, config=config, curve=True)
            tiles.append(viz.fit_tile(pic, 260, f"{how}, frame {frames - 1}: {err:.1f} deg"))
            curves["default" if config is None else "estimated"] = per
        means = [float(np.nanmean(v)) for v in curves.values()]
        title = (f"{cell.sequence}, {cell.label}: mean {means[0]:.2f} / {means[1]:.2f} deg; "
                 f"estimated thickness {s.shape.finger_thickness:.2f}, palm {s.shape.palm_width:.2f}")
        plot = viz.line_plot(curves, title, "local error (deg)",
                             size=(tiles[0].shape[1] * 2 + 4, tiles[0].shape[0]))
        rows.append(np.hstack([viz.grid(tiles, columns=2), viz.grid([plot], columns=1)]))
    viz.save_png(out, np.vstack(rows))


def motions_fit_picture(out: Path) -> None:
    """The model over the depth where the detector used to fail (``bench motions`` cells): the
    far upright arm, the palm edge-on in a turn, a wall a hand's width behind."""
    from tracker.bench_motions import CELLS

    cells = {c.name: c for c in CELLS}
    picks = [("gestures B, left at 0.8 m, tof", 60, None), ("gestures B, 1.0 m, tof", 100, None),
             ("gestures, turn +-150", 72, None), ("open, turn +-120", 100, None),
             ("gestures", 103, 640.0)]
    tiles = []
    for name, frame, wall in picks:
        pic, _, err = _tracked_fit(cells[name], frame + 1, wall)
        where = name + (f", wall at {wall / 1e3:.2f} m" if wall else "")
        tiles.append(viz.fit_tile(pic, 260, f"{where}, frame {frame}: {err:.1f} deg"))
    viz.save_png(out, viz.grid(tiles, columns=5))


def _held_still_tiles(frame: int, rows, showings) -> list:
    """Tiles of a real SR305 open-hand frame held still (shown 30 times at 30 fps, as
    tracker.bench_real.held_still does), a row per (name, TrackerConfig) of ``rows``: the
    fitted model over the depth at ``showings``; annotated tips as white rings, the model's
    tips as dots."""
    import cv2

    from tracker.bench_real import REAL_DIR, TIP_RADIUS_PX
    from tracker.evaluate import read_annotations
    from tracker.fit import segment_hand
    from tracker.io import RecordingReader
    from tracker.pipeline import Tracker
    from tracker.render import Renderer

    rec = REAL_DIR / "sr305-open-hand"
    R = RecordingReader(rec)
    K = R.intrinsics
    depth = R.depth_mm(frame)
    mask = segment_hand(depth, K).mask
    truth = {f: t for f, t in read_annotations(rec)["frames"][str(frame)]["fingertips"].items() if t}
    tiles, box = [], None
    for name, cfg in rows:
        with Tracker(K, hand="right", fps=30, config=cfg) as tr:
            for i in range(max(showings) + 1):
                s = tr.update(depth, t=i / 30)
                if i not in showings:
                    continue
                with Renderer(K, tr.model) as show:
                    labels = show.render(s.pose, with_points=False).labels
                # the hand's readings: the tracker's detected object (the measure's nearest
                # object is the person's belly on frames 0 and 1), at the camera's resolution
                obj = s.detection.object_mask if s.detection.object_mask is not None else mask
                obj = cv2.resize(obj.astype(np.uint8), depth.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0
                pic = viz.fit_picture(depth, obj, labels, crop=None)
                for t in truth.values():
                    cv2.circle(pic, (int(t[0]), int(t[1])), 8, (255, 255, 255), 1, cv2.LINE_AA)
                tips = tr.model_fingertips_px(s)
                pic = viz.draw_fingertips(pic, tips, radius=4)
                # cut to the annotated tips and the first showing's model (the measure's
                # nearest object, the mask, is the belly on some frames)
                if box is None:
                    ys, xs = np.nonzero(labels)
                    us, vs = zip(*truth.values())
                    box = (max(0, int(min(ys.min(), min(vs))) - 30), int(max(ys.max(), max(vs))) + 10,
                           max(0, int(min(xs.min(), min(us))) - 30), int(max(xs.max(), max(us))) + 30)
                pic = pic[box[0]:box[1], box[2]:box[3]]
                kept = sum(np.hypot(*(np.asarray(tips[f]) - t)) <= TIP_RADIUS_PX for f, t in truth.items())
                tiles.append(viz.fit_tile(pic, 220, f"{name}, showing {i}: {kept} of {len(truth)} tips"))
    return tiles


def held_still_picture(out: Path, frame: int = 5, showings=(0, 5, 10, 20, 29)) -> None:
    """A real SR305 frame held still: a row each for the tracker without the refinement of
    the motion's prediction (TrackerConfig.refine_prediction) and without the detected tips
    held in the image (RefineConfig.tracked_tip_weight), with the first, and with both (and
    the last pose kept as a candidate: now)."""
    from dataclasses import replace

    from tracker.config import TrackerConfig

    base = TrackerConfig()
    rows = (("neither", replace(base, refine_prediction=False, keep_last=False,
                                refine=replace(base.refine, tracked_tip_weight=0.0))),
            ("prediction", replace(base, keep_last=False, refine=replace(base.refine, tracked_tip_weight=0.0))),
            ("now", base))
    viz.save_png(out, viz.grid(_held_still_tiles(frame, rows, showings), columns=len(showings)))


def kept_pose_picture(out: Path, frames=(0, 2), showings=(0, 5, 10, 20, 29)) -> None:
    """The real open-hand frames whose model walked off when held still, before the last pose
    was kept as a candidate (TrackerConfig.keep_last) and now."""
    from dataclasses import replace

    from tracker.config import TrackerConfig

    rows = (("before", replace(TrackerConfig(), keep_last=False)), ("now", TrackerConfig()))
    tiles = [t for f in frames for t in _held_still_tiles(f, rows, showings)]
    viz.save_png(out, viz.grid(tiles, columns=len(showings)))


def start_scale_picture(out: Path) -> None:
    """The first frame of hands smaller than the model, started at the model's scale only and
    at the scales the open hand suggests (ShapeConfig.start_scale_step): the fitted model over
    the depth, with the mean error of the finger angles."""
    from dataclasses import replace

    from tracker import bench_variation as bv
    from tracker.config import TrackerConfig
    from tracker.fit import segment_hand
    from tracker.model import FINGER_ANGLE_INDEX
    from tracker.pipeline import Tracker

    base = TrackerConfig()
    rows = (("scale 1 only", replace(base, shape=replace(base.shape, start_scale_step=10.0))),
            ("with its scales", base))
    tiles = []
    K = Intrinsics.kinect_qvga()
    for cell in (bv.Cell("abduction", "scale", scale=0.9), bv.Cell("two-finger", "scale", scale=0.85)):
        p = cell.poses(1)[0]
        with Renderer(K, HandModel(cell.shape), background_mm=BACKGROUND_MM) as scene:
            depth = KinectNoise().apply(scene.render(p, with_points=False).depth_mm, np.random.default_rng(1))
        for name, cfg in rows:
            with Tracker(K, config=cfg) as tr:
                s = tr.update(depth)
                with Renderer(K, tr.model) as show:
                    labels = show.render(s.pose, with_points=False).labels
            err = np.degrees(np.abs(s.pose.angles - p.angles))[FINGER_ANGLE_INDEX].mean()
            pic = viz.fit_picture(depth, segment_hand(depth, K).mask, labels)
            tiles.append(viz.fit_tile(pic, 260, f"hand {cell.scale:g}, {name}: {s.shape.scale:.2f}, {err:.1f} deg"))
    viz.save_png(out, viz.grid(tiles, columns=4))


if __name__ == "__main__":
    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    hand_model_picture(docs / "hand_model.png")
    sequences_picture(docs / "synthetic_sequences.png")
    sr305_detection_picture(docs / "sr305_detection.png")
    fits = sr305_fit_pictures(docs)
    variation_fit_picture(docs / "fit_variations.png")
    held_still_picture(docs / "fit_held_still.png")
    kept_pose_picture(docs / "fit_kept_pose.png")
    start_scale_picture(docs / "start_scales.png")
    motions_fit_picture(docs / "fit_motions.png")
    builds_fit_picture(docs / "fit_builds.png")
    print("wrote docs/hand_model.png, docs/synthetic_sequences.png, docs/sr305_detection.png, "
          + ", ".join(str(p.relative_to(ROOT)) for p in fits) + ", docs/fit_variations.png, docs/fit_held_still.png, docs/fit_kept_pose.png, docs/start_scales.png, "
          "docs/fit_motions.png, docs/fit_builds.png")
