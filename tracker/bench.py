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


BENCHES = {"render": (bench_render, print_render)}


def run(name: str, json_path: str | None = None, **kw) -> dict:
    fn, show = BENCHES[name]
    res = fn(**kw)
    show(res)
    if json_path:
        Path(json_path).write_text(json.dumps(res, indent=2) + "\n")
    return res
