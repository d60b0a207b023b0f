"""Depth-camera noise models, each with its own camera (resolution, intrinsics, depth unit).

Three sensor classes, chosen with ``synth --noise``:

* ``kinect`` (:class:`KinectNoise`): Kinect v1 class structured light at 320 x 240, fx 285 px.
* ``tof`` (:class:`ToFNoise`): Kinect v2 / Azure Kinect class time of flight at 512 x 424,
  fx 365 px: flying pixels at depth edges, range noise, few holes.
* ``sr305`` (:class:`SR305Noise`): Intel RealSense SR305 coded structured light at 640 x 480,
  fx 476 px, 0.125 mm depth units: holes along silhouettes, the projector's shadow on one side,
  speckle dropouts, low and smooth axial noise. Its parameters are measured on the real SR305
  frames in ``assets/real`` (``scripts/measure_noise.py``, README "Camera noise models").

Every model turns a clean rendered depth image (mm, 0 = nothing) into a noisy one with
``apply(depth_mm, rng)``, vectorized over the pixels, deterministic for a given generator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .camera import Intrinsics

NOISES = ("none", "kinect", "tof", "sr305")


def depth_steps(d: np.ndarray, jump_mm: float) -> np.ndarray:
    """Pixels on either side of a depth step larger than ``jump_mm`` to a 4-neighbour."""
    pad = np.pad(d, 1, mode="edge")
    step = np.zeros(d.shape, bool)
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nb = pad[1 + dv:1 + dv + d.shape[0], 1 + du:1 + du + d.shape[1]]
        step |= np.abs(nb - d) > jump_mm
    return step


def projector_shadow(depth_mm: np.ndarray, fx: float, baseline_m: float) -> np.ndarray:
    """Pixels the projector cannot light, for a projector ``baseline_m`` to the camera's left.

    A surface point at pixel u and depth z is lit along projector column
    u_p = u + fx b / z. Scanning a row left to right, the projector's columns must grow; a
    point whose u_p is below that of any point to its left is hidden from the projector by it
    (the occlusion test of stereo, e.g. Scharstein & Szeliski 2002). The shadow so lies right
    of near edges and is fx b (1/z_near - 1/z_far) pixels wide. Pixels without a surface
    (0) neither cast nor receive shadow.
    """
    d = np.asarray(depth_mm, np.float64)
    valid = d > 0
    u = np.arange(d.shape[1], dtype=np.float64)[None, :]
    with np.errstate(divide="ignore"):
        up = np.where(valid, u + fx * baseline_m * 1e3 / np.where(valid, d, 1.0), -np.inf)
    before = np.maximum.accumulate(up, axis=1)
    before = np.concatenate([np.full((d.shape[0], 1), -np.inf), before[:, :-1]], axis=1)
    return valid & (up < before - 1e-9)


def smooth_field(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """A zero-mean, unit-variance Gaussian random field, correlated over about ``sigma_px``."""
    white = rng.standard_normal(shape).astype(np.float32)
    if sigma_px <= 0:
        return white
    f = cv2.GaussianBlur(white, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
    # the blur of unit white noise has variance 1 / (4 pi sigma^2)
    return f * np.float32(2.0 * np.sqrt(np.pi) * sigma_px)


def _distance_from(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance (px) of every pixel to the nearest pixel of ``mask`` (0 on it)."""
    if not mask.any():
        return np.full(mask.shape, np.inf, np.float32)
    return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _quantize(depth_mm: np.ndarray, unit_mm: float) -> np.ndarray:
    return (np.round(depth_mm / unit_mm) * unit_mm).astype(np.float32)


# --------------------------------------------------------------------------- Kinect v1

@dataclass(frozen=True)
class KinectNoise:
    """Kinect-class depth noise (all lengths in metres unless noted).

    disparity_step : depth quantization dz = disparity_step * z^2 (Khoshelham & Elberink 2012).
    sigma0, sigma2, z_ref : axial noise sigma(z) = sigma0 + sigma2 (z - z_ref)^2 (Nguyen 2012).
    edge_jump_mm : a depth step this large between neighbours is a silhouette.
    edge_drop : probability that a silhouette pixel has no reading.
    shadow_px : width of the projector shadow right of near edges (pixels without reading).
    dropout : probability of an isolated missing pixel anywhere.
    camera : the Kinect v1 depth camera at 320 x 240 (the paper's section 9).
    """

    disparity_step: float = 2.85e-3
    sigma0: float = 0.0012
    sigma2: float = 0.0019
    z_ref: float = 0.4
    edge_jump_mm: float = 25.0
    edge_drop: float = 0.5
    shadow_px: int = 2
    dropout: float = 0.002
    camera: Intrinsics = field(default_factory=Intrinsics.kinect_qvga)
    depth_unit_mm: float = 1.0

    def apply(self, depth_mm: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of a clean depth image (mm, 0 = no reading)."""
        d = depth_mm.astype(np.float64)
        valid = d > 0
        # silhouettes: a big step to any 4-neighbour (pixels on both sides of the step)
        step = depth_steps(d, self.edge_jump_mm)
        missing = step & (rng.random(d.shape) < self.edge_drop)
        # shadow of the projector (offset along +u): far pixels just right of a near edge
        near_edge = np.zeros(d.shape, bool)
        near_edge[:, :-1] = (d[:, 1:] - d[:, :-1]) > self.edge_jump_mm
        for s in range(1, self.shadow_px + 1):
            missing[:, s:] |= near_edge[:, :-s]
        missing |= rng.random(d.shape) < self.dropout
        z = d * 1e-3
        sigma = self.sigma0 + self.sigma2 * (z - self.z_ref) ** 2
        z = z + rng.standard_normal(d.shape) * sigma
        with np.errstate(divide="ignore"):
            disparity = np.round(1.0 / z / self.disparity_step) * self.disparity_step
            z = 1.0 / disparity
        out = np.where(valid & ~missing, z * 1e3, 0.0)
        return out.astype(np.float32)


# --------------------------------------------------------------------------- time of flight

def _tof_camera() -> Intrinsics:
    # Kinect v2 depth: 512 x 424 over a 70.6 x 60 deg field of view, fx = fy of about 365 px
    # (libfreenect2's factory values 365.5; Fankhauser et al. 2015 calibrated 365-368)
    return Intrinsics(fx=365.0, fy=365.0, cx=255.5, cy=211.5, width=512, height=424)


@dataclass(frozen=True)
class ToFNoise:
    """Kinect v2 / Azure Kinect class time-of-flight depth noise.

    A continuous-wave ToF pixel measures the phase of the light it gathers. Where its
    footprint straddles a depth edge it gathers light from both surfaces, and the phase of the
    sum puts it between them: the *flying* (mixed) pixels that Sarbolandi et al. (2015,
    "Kinect range sensing: structured-light versus time-of-flight Kinect", CVIU 139) find at
    every jump edge of the Kinect v2 and never for the structured-light Kinect v1, and that
    Tölgyessy et al. (2021, Sensors 21(2):413) still find on the Azure Kinect. Its range noise
    is low, a millimetre or two at arm's length, and grows only slowly with distance and with
    the surface's turn from the ray (Sarbolandi et al. 2015; the empirical model of Fankhauser
    et al. 2015, "Kinect v2 for mobile robot navigation: evaluation and modeling", ICAR), and
    it needs no projector baseline, so there is no shadow and few holes.

    Model, per pixel:

    * edge pixels (a 4-neighbour ``edge_jump_mm`` away) see both the near surface z_n and the
      far one z_f (the least and greatest depth of their 3 x 3 neighbourhood). A pixel centred
      on the near side covers it by c ~ U(0.5, 1), one on the far side by c ~ U(0, 0.5): the
      edge crosses the footprint at a uniform sub-pixel position. ``flying`` of them read the
      mix: the depth of the summed returns, each weighted by its amplitude c / z^2 (a
      first-order phasor sum). The sensor's own filter drops ``edge_drop`` of edge pixels;
    * range noise sigma(z, theta) = (sigma0 + sigma2 z^2) / sqrt(cos theta): 1.5 mm head-on at
      0.6 m, 3 mm at 2 m, more where the surface turns away (the return's amplitude falls
      with cos theta, and the phase noise grows as one over its square root);
    * ``dropout`` isolated missing pixels; readings beyond ``max_range_m`` are none;
    * depth in whole millimetres (the sensors' 16-bit mm output).
    """

    edge_jump_mm: float = 20.0
    flying: float = 0.8
    edge_drop: float = 0.05
    sigma0: float = 1.35e-3
    sigma2: float = 0.42e-3
    min_cos: float = 0.15
    dropout: float = 5e-4
    max_range_m: float = 4.5
    camera: Intrinsics = field(default_factory=_tof_camera)
    depth_unit_mm: float = 1.0

    def sigma_m(self, z_m: np.ndarray, cos_theta: np.ndarray | float = 1.0) -> np.ndarray:
        """Range noise (m) at depth ``z_m`` for a surface turned ``theta`` from the ray."""
        return (self.sigma0 + self.sigma2 * np.asarray(z_m) ** 2) / \
            np.sqrt(np.maximum(cos_theta, self.min_cos))

    def apply(self, depth_mm: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of a clean depth image (mm, 0 = no reading)."""
        d = np.asarray(depth_mm, np.float64)
        valid = d > 0
        big = np.where(valid, d, np.inf)
        near = cv2.erode(big.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.float64)
        near = np.where(np.isfinite(near), near, d)
        far = cv2.dilate(np.where(valid, d, 0.0).astype(np.float32), np.ones((3, 3), np.uint8))
        edge = valid & depth_steps(np.where(valid, d, 0.0), self.edge_jump_mm)
        on_near = np.abs(d - near) <= np.abs(far - d)
        u = rng.random(d.shape)
        c = np.where(on_near, 0.5 + 0.5 * u, 0.5 * u)            # share of the near surface
        wn, wf = c / np.maximum(near, 1.0) ** 2, (1.0 - c) / np.maximum(far, 1.0) ** 2
        mixed = (wn * near + wf * far) / np.maximum(wn + wf, 1e-30)
        fly = edge & (rng.random(d.shape) < self.flying) & (far > 0)
        z = np.where(fly, mixed, d)
        # incidence: the surface normal from the clean depth's gradient (metric)
        fx = self.camera.fx * d.shape[1] / self.camera.width
        gv, gu = np.gradient(d)
        px_mm = np.maximum(d, 1.0) / fx                    # one pixel's footprint (mm)
        slope2 = (gu / px_mm) ** 2 + (gv / px_mm) ** 2
        cos_t = 1.0 / np.sqrt(1.0 + np.minimum(slope2, 1e6))
        z = z + rng.standard_normal(d.shape) * self.sigma_m(z * 1e-3, cos_t) * 1e3
        missing = (edge & (rng.random(d.shape) < self.edge_drop)) | (rng.random(d.shape) < self.dropout)
        missing |= z > self.max_range_m * 1e3
        return _quantize(np.where(valid & ~missing, z, 0.0), self.depth_unit_mm)


# --------------------------------------------------------------------------- RealSense SR305

def _sr305_camera() -> Intrinsics:
    # the intrinsics of the real SR305 recordings in assets/real (640 x 480)
    return Intrinsics(fx=476.007, fy=476.007, cx=313.683, cy=242.755, width=640, height=480)


@dataclass(frozen=True)
class SR305Noise:
    """Intel RealSense SR305 (the SR300's coded-light camera) depth noise at 640 x 480.

    The SR305 decodes a sequence of projected infrared line patterns (Zabatani et al. 2020,
    "Intel RealSense SR300 coded light depth camera", IEEE TPAMI 42(10)); it is made for the
    0.2 to 1.5 m of a hand or a face (librealsense's camera specifications). Measured on the
    real frames in ``assets/real`` (``scripts/measure_noise.py``), its depth differs from the
    clean one by:

    * **the projector's shadow**: the projector sits ``baseline_m`` to the camera's left, so
      a strip right of every near edge is never lit (:func:`projector_shadow`), on the hand
      itself too (a finger in front of the palm);
    * **edge holes**: patterns are not decoded near depth steps, on both sides: every pixel
      closer to a step than a ragged erosion depth has no reading. The depth is a smooth random
      field along the edge, ``edge_px`` +- ``edge_px_sd`` pixels, correlated over
      ``edge_corr_px``;
    * **speckle**: blobs of a few pixels without reading, ``speckle`` of the pixels;
    * **axial noise**: low and smooth (the camera filters its depth): Gaussian, correlated over
      ``noise_corr_px``, of ``sigma_ref_m`` at ``z_ref_m`` growing as z^2 (triangulation);
    * **range**: nothing nearer than ``min_range_m`` or beyond ``max_range_m`` (the body
      behind a hand is seen, a room's far wall is not);
    * **units**: the depth in 0.125 mm steps, as the real recordings store it.
    """

    baseline_m: float = 0.048
    edge_jump_mm: float = 20.0
    edge_px: float = 1.7
    edge_px_sd: float = 1.0
    edge_corr_px: float = 2.0
    speckle: float = 1.2e-3
    speckle_px: float = 2.2
    sigma_ref_m: float = 0.2e-3
    z_ref_m: float = 0.6
    noise_corr_px: float = 2.0
    min_range_m: float = 0.2
    max_range_m: float = 1.5
    camera: Intrinsics = field(default_factory=_sr305_camera)
    depth_unit_mm: float = 0.125

    def apply(self, depth_mm: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of a clean depth image (mm, 0 = no reading), in 0.125 mm steps."""
        d = np.asarray(depth_mm, np.float64)
        valid = d > 0
        shape = d.shape
        fx = self.camera.fx * shape[1] / self.camera.width
        missing = projector_shadow(d, fx, self.baseline_m)
        dist = _distance_from(depth_steps(np.where(valid, d, 0.0), self.edge_jump_mm))
        erosion = self.edge_px + self.edge_px_sd * smooth_field(shape, rng, self.edge_corr_px)
        missing |= dist < erosion
        # speckle: seeds grown into blobs of about speckle_px radius
        seeds = rng.random(shape) < self.speckle / max(np.pi * self.speckle_px ** 2, 1.0)
        missing |= _distance_from(seeds) < self.speckle_px * (0.5 + rng.random(shape))
        z = d * 1e-3
        sigma = self.sigma_ref_m * (z / self.z_ref_m) ** 2
        z = z + sigma * smooth_field(shape, rng, self.noise_corr_px)
        missing |= (z < self.min_range_m) | (z > self.max_range_m)
        return _quantize(np.where(valid & ~missing, z * 1e3, 0.0), self.depth_unit_mm)


MODELS = {"kinect": KinectNoise, "tof": ToFNoise, "sr305": SR305Noise}


def noise_model(name: str):
    """The noise model called ``name`` (None for ``"none"``); ValueError names the choices."""
    if name == "none":
        return None
    if name not in MODELS:
        raise ValueError(f"unknown noise model {name!r}; choose one of {', '.join(NOISES)}")
    return MODELS[name]()


def camera_of(name: str) -> Intrinsics:
    """The camera a noise model renders at (``none``: the Kinect's, 320 x 240)."""
    model = noise_model(name)
    return Intrinsics.kinect_qvga() if model is None else model.camera


def depth_unit_of(name: str) -> float:
    """The depth unit (mm) of a noise model's recordings (``none``: 1 mm)."""
    model = noise_model(name)
    return 1.0 if model is None else model.depth_unit_mm
