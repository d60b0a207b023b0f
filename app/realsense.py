"""An Intel RealSense depth camera (D400 series, SR300/SR305) as a source, through pyrealsense2.

:func:`search_realsense` is bounded in time, so a machine without a camera never hangs.
:meth:`RealSenseSource.open` starts the first camera's depth stream (z16, 640 x 480 at 30 fps
by default, which both families give; the camera's default depth stream otherwise) and
takes its intrinsics and depth scale from the started stream, as the camera reports them: a
D400's depth comes in 1 mm units, an SR300/SR305's in 1/8 mm. librealsense's pixel
coordinates have (0, 0) at the centre of the top-left pixel and its depth is along the optical
axis, as in docs/conventions.md; the SR300's small inverse Brown-Conrady distortion is
ignored.

:class:`RealSenseSource` itself only reads a pipeline: each :meth:`~RealSenseSource.read`
takes every frame that queued up since the last one, gives the newest to the tracker (cropped
to 4:3 and scaled) and all of them, at the camera's own resolution and depth unit, to the
recorder; gaps in the frame numbers are frames the camera dropped, and are counted.
"""

from __future__ import annotations

import logging
from typing import Any, Callable

import numpy as np

from tracker.camera import Intrinsics

from .bounded import bounded
from .config import SourceConfig
from .sources import DepthFrame, LiveSource, RawFrame, SourceError, fit_depth

log = logging.getLogger("app")


def _rs(rs: Any = None) -> Any:
    if rs is not None:
        return rs
    import pyrealsense2

    return pyrealsense2


def search_realsense(timeout: float = 3.0, rs: Any = None) -> tuple[list[dict], str]:
    """Every attached RealSense camera as ``{"name", "serial", "product_line"}``, found within
    ``timeout`` s, and why there is none when the list is empty (pyrealsense2 missing, the
    search failed or timed out). ``rs``: the pyrealsense2 module (tests give a fake one)."""
    def search():
        mod = _rs(rs)
        found = []
        for dev in mod.context().query_devices():
            info = mod.camera_info
            get = (lambda key: dev.get_info(key) if dev.supports(key) else "")
            found.append({"name": get(info.name) or "RealSense", "serial": get(info.serial_number),
                          "product_line": get(info.product_line)})
        return found

    try:
        devices = bounded(search, timeout, "the RealSense search", SourceError)
    except SourceError as e:
        return [], str(e)
    return devices, "" if devices else "no device attached"


def _start(rs: Any, device: dict, config: SourceConfig):
    """Start ``device``'s depth stream: (pipeline, intrinsics, depth unit in mm)."""
    w, h = config.realsense_size
    pipeline = rs.pipeline()
    cfg = rs.config()
    if device["serial"]:
        cfg.enable_device(device["serial"])
    cfg.enable_stream(rs.stream.depth, w, h, rs.format.z16, config.realsense_fps)
    try:
        profile = pipeline.start(cfg)
    except RuntimeError as e:            # that size is not offered: any depth stream
        log.info("the RealSense camera has no %d x %d depth at %d fps (%s); taking its default",
                 w, h, config.realsense_fps, " ".join(str(e).split())[:120])
        cfg = rs.config()
        if device["serial"]:
            cfg.enable_device(device["serial"])
        cfg.enable_stream(rs.stream.depth)
        profile = pipeline.start(cfg)
    scale_m = float(profile.get_device().first_depth_sensor().get_depth_scale())
    i = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
    K = Intrinsics(float(i.fx), float(i.fy), float(i.ppx), float(i.ppy), int(i.width), int(i.height))
    return pipeline, K, scale_m * 1e3


class RealSenseSource(LiveSource):
    """Depth frames from a pyrealsense2 pipeline (uint16 z16 frames, ``unit_mm`` each).

    Parameters
    ----------
    pipeline : ``rs.pipeline`` (or anything with ``wait_for_frames(timeout_ms)``,
        ``poll_for_frames()`` and ``stop()``) whose framesets hold a depth frame
        (``get_depth_frame()``: ``get_data()``, ``get_frame_number()``, ``get_timestamp()`` in ms).
    intrinsics : of the depth frames, as the camera reports them.
    unit_mm : the depth scale, in mm per unit.
    name : shown to the user.
    config : SourceConfig
    hand : "right" | "left"
    fps : the stream's frame rate.
    on_close : stops the pipeline (default: ``pipeline.stop()``).

    Use :meth:`open` to find and start a camera.
    """

    kind = "realsense"

    def __init__(self, pipeline: Any, intrinsics: Intrinsics, unit_mm: float, name: str,
                 config: SourceConfig = SourceConfig(), hand: str = "right", fps: float = 30.0,
                 on_close: Callable[[], None] | None = None):
        if not unit_mm > 0:
            raise SourceError(f"the RealSense camera reports a depth scale of {unit_mm} mm, not positive")
        self.unit_mm, self.K_raw, self._pipeline = float(unit_mm), intrinsics, pipeline
        _, K = fit_depth(np.zeros((intrinsics.height, intrinsics.width), np.float32), intrinsics,
                         config.width, config.height)
        super().__init__(name, K, hand, fps, config, on_close if on_close is not None else pipeline.stop)

    @classmethod
    def open(cls, config: SourceConfig = SourceConfig(), hand: str = "right", rs: Any = None) -> "RealSenseSource":
        """The first attached RealSense camera, started; SourceError (one line) when there is none."""
        devices, why = search_realsense(config.realsense_search_s, rs)
        if not devices:
            raise SourceError(f"no RealSense camera found ({why})")
        dev = devices[0]
        mod = _rs(rs)
        pipeline, K, unit_mm = bounded(lambda: _start(mod, dev, config), config.realsense_connect_s,
                                       "starting the RealSense depth stream", SourceError)
        name = f"{dev['name']} {dev['serial']}".strip()
        log.info("%s: depth %d x %d, fx %.1f px, %g mm per unit", name, K.width, K.height, K.fx, unit_mm)
        return cls(pipeline, K, unit_mm, name, config, hand, float(config.realsense_fps))

    def _raw(self, frameset) -> RawFrame:
        depth = frameset.get_depth_frame()
        if not depth:
            raise SourceError("the RealSense camera sent a frame set without depth")
        data = np.array(np.asanyarray(depth.get_data()), dtype=np.uint16, copy=True)   # its buffer is reused
        K = self.K_raw
        if data.shape != (K.height, K.width):
            raise SourceError(f"the RealSense camera sent a depth frame of shape {data.shape}, "
                              f"expected ({K.height}, {K.width})")
        t, dropped = self._stamp(int(depth.get_frame_number()), float(depth.get_timestamp()) / 1e3)
        return RawFrame(data, self.unit_mm, K, t, dropped)

    def read(self) -> DepthFrame:
        """The newest frame, with every frame delivered since the last read.

        Raises
        ------
        SourceError
            When no frame comes within ``config.camera_frame_timeout_s`` or the camera fails
            (pyrealsense2 raises RuntimeError for both).
        """
        timeout = self.config.camera_frame_timeout_s
        try:
            sets = [self._pipeline.wait_for_frames(int(timeout * 1000))]
            while len(sets) < 64:
                more = self._pipeline.poll_for_frames()
                if not more:
                    break
                sets.append(more)
        except RuntimeError as e:
            text = " ".join(str(e).split())[:200]
            if "didn't arrive" in text:
                raise SourceError(f"the RealSense camera sent no frame for {timeout:g} s (unplugged?)") from None
            raise SourceError(f"the RealSense camera stopped ({text})") from None
        return self._deliver([self._raw(s) for s in sets])
