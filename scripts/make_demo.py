#!/usr/bin/env python3
"""Render the bundled demo recording ``assets/demo``: the synthetic hand playing its melody.

320 x 240 at 30 fps with Kinect-class noise, written with :class:`tracker.io.RecordingWriter`
(the recording format of docs/conventions.md). The background is out of the sensor's range (no reading),
as in a room seen from more than 1.5 m, which keeps the PNGs small; they are then re-encoded at
the strongest PNG compression (same pixels). ``meta.json`` lists the melody's notes.

Usage: python scripts/make_demo.py [--out assets/demo] [--seconds 6.2] [--overwrite]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from app.performance import melody  # noqa: E402
from tracker.camera import Intrinsics  # noqa: E402
from tracker.io import RecordingMeta, RecordingReader, RecordingWriter  # noqa: E402
from tracker.model import HandModel  # noqa: E402
from tracker.render import Renderer  # noqa: E402
from tracker.synth import KinectNoise  # noqa: E402

FPS = 30.0
#: the first notes of the melody: a few seconds keep the folder near 1 MB
DEMO_SECONDS = 6.2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "assets" / "demo"))
    parser.add_argument("--seconds", type=float, default=None, help=f"default: {6.2} s, the first seven notes of the melody")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    perf = melody()
    seconds = args.seconds or DEMO_SECONDS
    K = Intrinsics.kinect_qvga()
    notes = [{"t": e.t, "finger": e.finger} for e in perf.expected if e.t < seconds]
    meta = RecordingMeta(width=K.width, height=K.height, intrinsics=K, depth_unit_mm=1.0, fps=FPS,
                         hand="right", source="synthetic",
                         extra={"sequence": "melody", "noise": "kinect", "notes": notes})
    rng = np.random.default_rng(0)
    noise = KinectNoise()
    n = int(round(seconds * FPS))
    with Renderer(K, HandModel(), background_mm=None) as renderer, \
            RecordingWriter(args.out, meta, overwrite=args.overwrite) as writer:
        for i in range(n):
            depth = noise.apply(renderer.render(perf.pose_at(i / FPS), with_points=False).depth_mm, rng)
            writer.write(depth, t=i / FPS)
    for png in sorted((Path(args.out) / "depth").glob("*.png")):
        img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if ok and len(buf) < png.stat().st_size:
            png.write_bytes(buf.tobytes())
    rec = RecordingReader(args.out)          # validate what was written
    size = sum(p.stat().st_size for p in Path(args.out).rglob("*") if p.is_file())
    print(f"wrote {len(rec)} frames ({seconds:g} s, {len(notes)} notes) to {args.out}: {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
