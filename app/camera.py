"""The OAK-D depth camera (Luxonis, depthai v3 API) as a source of the instrument.

:func:`search_cameras` is bounded in time, so a machine without a camera never hangs (depthai's
``Pipeline()`` alone blocks for about 11 s when no device is attached, so nothing is built before
a device is found). :meth:`CameraSource.open` starts the device's stereo-depth pipeline, aligned
to the colour camera (CAM_A), with the factory calibration's intrinsics.

:class:`CameraSource` itself only reads a message queue: each :meth:`~CameraSource.read` takes
every frame that queued up since the last one, gives the newest to the tracker (cropped to 4:3
and scaled) and all of them, at the camera's own resolution, to the recorder; gaps in the
frames' sequence numbers are frames the device queue dropped, and are counted.
"""

from __future__ import annotations

import os
from datetime import timedelta
from typing import Any, Callable

import numpy as np

from tracker.camera import Intrinsics

from .bounded import bounded
from .config import SourceConfig
from .sources import DepthFrame, LiveSource, RawFrame, SourceError, fit_depth


def search_cameras(timeout: float = 3.0) -> tuple[list, str]:
    """depthai DeviceInfo of every attached OAK device, found within ``timeout`` seconds, and
    why there is none when the list is empty (depthai missing, the search failed or timed out)."""
    os.environ.setdefault("DEPTHAI_LEVEL", "error")   # no USB-protocol warnings at import

    def search():
        import depthai as dai

        return list(dai.Device.getAllAvailableDevices())

    try:
        devices = bounded(search, timeout, "the device search", SourceError)
    except SourceError as e:
        return [], str(e)
    return devices, "" if devices else "no device attached"


def find_cameras(timeout: float = 3.0) -> list:
    """The attached OAK devices (:func:`search_cameras` without the reason)."""
    return search_cameras(timeout)[0]


def _start_device(device_info, config: SourceConfig):
    """The running depth pipeline of ``device_info``: (queue, intrinsics_for, close)."""
    import depthai as dai

    w, h = config.camera_size

    def start():
        device = dai.Device(device_info)
        pipeline = dai.Pipeline(device)
        left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
        right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
        stereo = pipeline.create(dai.node.StereoDepth)
        stereo.setDefaultProfilePreset(dai.node.StereoDepth.PresetMode.DEFAULT)
        stereo.setLeftRightCheck(True)
        stereo.setSubpixel(True)
        stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
        stereo.setOutputSize(w, h)
        left.requestOutput((w, h), fps=config.camera_fps).link(stereo.left)
        right.requestOutput((w, h), fps=config.camera_fps).link(stereo.right)
        # not blocking: a slow reader must never stall the device; what overflows is counted
        # from the sequence numbers
        queue = stereo.depth.createOutputQueue(maxSize=config.camera_queue, blocking=False)
        pipeline.start()
        return device, pipeline, queue

    device, pipeline, queue = bounded(start, config.camera_connect_s,
                                      "starting the OAK-D depth pipeline", SourceError)
    calib = device.readCalibration()

    def intrinsics_for(width: int, height: int) -> Intrinsics:
        M = np.asarray(calib.getCameraIntrinsics(dai.CameraBoardSocket.CAM_A, width, height))
        return Intrinsics(float(M[0, 0]), float(M[1, 1]), float(M[0, 2]), float(M[1, 2]), width, height)

    def close():
        pipeline.stop()
        device.close()

    return queue, intrinsics_for, close


class CameraSource(LiveSource):
    """Depth frames from a depthai message queue (an OAK-D's stereo depth, uint16 mm).

    Parameters
    ----------
    queue : depthai ``MessageQueue`` (or anything with ``get(timedelta)`` and ``tryGetAll()``)
        of depth ``ImgFrame`` messages (``getFrame()``, ``getSequenceNum()``, ``getTimestamp()``).
    intrinsics_for : (width, height) -> Intrinsics of the depth at that size.
    name : shown to the user.
    config : SourceConfig
    hand : "right" | "left"
    on_close : releases the device.

    Use :meth:`open` to find and start a device.
    """

    kind = "camera"

    def __init__(self, queue: Any, intrinsics_for: Callable[[int, int], Intrinsics], name: str,
                 config: SourceConfig = SourceConfig(), hand: str = "right",
                 on_close: Callable[[], None] | None = None):
        self._queue, self._intrinsics_for = queue, intrinsics_for
        self._K_raw: Intrinsics | None = None
        w, h = config.camera_size
        _, K = fit_depth(np.zeros((h, w), np.float32), intrinsics_for(w, h), config.width, config.height)
        super().__init__(name, K, hand, config.camera_fps, config, on_close)

    @classmethod
    def open(cls, config: SourceConfig = SourceConfig(), hand: str = "right") -> "CameraSource":
        """The first attached OAK-D, started; SourceError (one line) when there is none."""
        devices, why = search_cameras(config.camera_search_s)
        if not devices:
            raise SourceError(f"no OAK-D camera found ({why})")
        info = devices[0]
        name = getattr(info, "deviceId", None) or getattr(info, "name", "") or "OAK-D"
        queue, intrinsics_for, close = _start_device(info, config)
        return cls(queue, intrinsics_for, f"OAK-D camera {name}", config, hand, close)

    def _raw(self, msg) -> RawFrame:
        data = np.asarray(msg.getFrame())
        if data.ndim != 2:
            raise SourceError(f"the OAK-D camera sent a depth frame of shape {data.shape}, expected (H, W)")
        h, w = data.shape
        if self._K_raw is None or (self._K_raw.width, self._K_raw.height) != (w, h):
            self._K_raw = self._intrinsics_for(w, h)
        t, dropped = self._stamp(int(msg.getSequenceNum()), msg.getTimestamp().total_seconds())
        return RawFrame(data.astype(np.uint16, copy=False), 1.0, self._K_raw, t, dropped)

    def read(self) -> DepthFrame:
        """The newest frame, with every frame delivered since the last read.

        Raises
        ------
        SourceError
            When no frame comes within ``config.camera_frame_timeout_s`` or the device fails
            (depthai raises RuntimeError when it is unplugged).
        """
        try:
            msg = self._queue.get(timedelta(seconds=self.config.camera_frame_timeout_s))
            msgs = [msg, *self._queue.tryGetAll()] if msg is not None else []
        except RuntimeError as e:
            raise SourceError(f"the OAK-D camera stopped ({' '.join(str(e).split())[:200]})") from None
        if not msgs:
            raise SourceError(f"the OAK-D camera sent no frame for {self.config.camera_frame_timeout_s:g} s "
                              "(unplugged?)")
        return self._deliver([self._raw(m) for m in msgs])
