"""Offscreen rendering of the hand model with pyrender: depth (mm), part labels, point cloud.

The paper's model "generates a depth image F_D^m, 3D point cloud F_V^m and hand part label image
F_L^m" for a pose (section 4); this module does that. One :class:`Renderer` holds one OpenGL
context and one scene whose nodes are the rigid skin pieces, so a new pose only moves nodes.

Platform: EGL (Mesa llvmpipe on machines without a GPU), else OSMesa when libEGL is absent.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from dataclasses import dataclass

import numpy as np
import trimesh

from .camera import Intrinsics, depth_to_points
from .model import HandModel, LABELS, Pose

if "PYOPENGL_PLATFORM" not in os.environ:
    # Must be decided before OpenGL is first imported; OSMesa only when EGL is missing.
    no_egl = ctypes.util.find_library("EGL") is None
    os.environ["PYOPENGL_PLATFORM"] = "osmesa" if no_egl and ctypes.util.find_library("OSMesa") else "egl"
# Mesa's software rasterizer (llvmpipe) hands each draw to a thread per core by default; the
# tracker's renders are small windows and the hand-off costs more than it saves (measured on 2
# cores: the whole tracking loop 35 -> 27 ms a frame, every stage faster, pictures identical).
# Read when Mesa loads, so it is set here; a user's own setting wins.
os.environ.setdefault("LP_NUM_THREADS", "0")
if "OpenGL" not in sys.modules:
    import OpenGL

    # PyOpenGL checks glGetError after every call by default; that Python overhead is most of
    # a frame here (about 20 draws a frame). pyrender still raises on failed contexts.
    OpenGL.ERROR_CHECKING = False
    if os.environ["PYOPENGL_PLATFORM"] == "egl":
        import OpenGL.raw.EGL._errors as _egl_errors

        # PyOpenGL 3.1.0 (pinned by pyrender) forgets to define this when checking is off.
        if not hasattr(_egl_errors, "_error_checker"):
            _egl_errors._error_checker = None
if not hasattr(np, "infty"):  # pyrender still uses np.infty, removed in numpy 2
    np.infty = np.inf

import pyrender  # noqa: E402
import pyrender.renderer as _pr_renderer  # noqa: E402
from OpenGL import GL as _GL  # noqa: E402


def _single_sample_storage(target, samples, internalformat, width, height):
    # pyrender always renders into a 4x multisample buffer; resolving it blends the flat label
    # colours of neighbouring parts into colours of other labels. One sample keeps every
    # label exact (and is faster on a software rasterizer).
    _GL.glRenderbufferStorageMultisample(target, 0, internalformat, width, height)


_pr_renderer.glRenderbufferStorageMultisample = _single_sample_storage


def pyrender_camera(K: Intrinsics, znear: float = 0.05, zfar: float = 12.0):
    """A pyrender camera for ``K``. pyrender puts pixel centres at +0.5, ours are integers."""
    return pyrender.IntrinsicsCamera(K.fx, K.fy, K.cx + 0.5, K.cy + 0.5, znear, zfar)


class RenderError(RuntimeError):
    """Offscreen OpenGL is not available; the message says what to install."""


#: colour of each label in the flat pass: red channel = label * LABEL_STEP
LABEL_STEP = 32


@dataclass
class Rendering:
    """What the model generates for one pose."""

    depth_mm: np.ndarray   # (H, W) float32, millimetres along the optical axis, 0 = nothing
    labels: np.ndarray     # (H, W) uint8 part labels (docs/conventions.md), 0 = background
    points: np.ndarray     # (N, 3) back-projected hand pixels (labels > 0), metres
    pixels: np.ndarray     # (N, 2) their (row, column)


def render_window(uv: np.ndarray, K: Intrinsics, margin: int = 2, quantum: int = 32) -> tuple:
    """The window (u0, v0, width, height) of the image holding the pixels ``uv`` (N, 2), with
    ``margin`` pixels around; sizes are whole multiples of ``quantum`` (the framebuffer is only
    made again when the size changes), and the window lies inside the image."""
    lo = np.floor(uv.min(0)).astype(int) - margin
    hi = np.ceil(uv.max(0)).astype(int) + margin + 1
    out = []
    for a, b, size in ((lo[0], hi[0], K.width), (lo[1], hi[1], K.height)):
        a, b = max(a, 0), min(b, size)
        n = min(size, max(quantum, -(-(b - a) // quantum) * quantum))
        a = min(max(0, a - (n - (b - a)) // 2), size - n)
        out.append((a, n))
    return out[0][0], out[1][0], out[0][1], out[1][1]


class Renderer:
    """Reusable offscreen renderer of a :class:`HandModel` seen by a camera ``intrinsics``.

    Parameters
    ----------
    intrinsics : Intrinsics
    model : HandModel
    background_mm : float, optional
        Distance of a fronto-parallel wall behind the hand (label 0); ``None`` for no wall.
    znear, zfar : float
        Clipping planes in metres.
    cull : bool
        Skip the triangles facing away from the camera (the skin pieces are closed and
        outward-wound, so the picture is the same; faster on a software rasterizer).
    """

    def __init__(self, intrinsics: Intrinsics, model: HandModel | None = None,
                 background_mm: float | None = None, znear: float = 0.05, zfar: float = 12.0,
                 cull: bool = False):
        self.intrinsics = intrinsics
        self.background_mm = background_mm
        self._flags = pyrender.RenderFlags.FLAT | (0 if cull else pyrender.RenderFlags.SKIP_CULL_FACES)
        K = intrinsics
        self._camera = pyrender_camera(K, znear, zfar)
        try:
            self._gl = pyrender.OffscreenRenderer(K.width, K.height)
        except Exception as e:  # noqa: BLE001 - any OpenGL/EGL failure gets one clear message
            plat = os.environ.get("PYOPENGL_PLATFORM")
            raise RenderError(
                f"offscreen OpenGL ({plat}) failed: {type(e).__name__}: {str(e).strip()[:200]}. "
                "Install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 (EGL), or libosmesa6 with "
                "PyOpenGL>=3.1.10 and PYOPENGL_PLATFORM=osmesa") from None
        self._gl_shaded = None
        self.set_model(model or HandModel())

    # ---- scene
    def set_model(self, model: HandModel) -> None:
        """Use another hand (size or side); rebuilds the scene once."""
        self.model = model
        self.scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=[1.0, 1.0, 1.0])
        self.scene.add(self._camera, pose=np.eye(4))
        self._hand_node = None
        sk = model.skin
        self._faces = sk.faces.astype(np.uint32)
        # Labels travel as vertex colours (red = label * LABEL_STEP) so the whole hand is one
        # draw call: per-draw overhead of PyOpenGL dominates a frame on a software rasterizer.
        self._colors = np.zeros((len(sk.vertices), 4), np.float32)
        self._colors[:, 0] = sk.label * (LABEL_STEP / 255.0)
        self._colors[:, 3] = 1.0
        if self.background_mm is not None:
            d = self.background_mm / 1000.0
            K = self.intrinsics
            hw, hh = 0.6 * K.width * d / K.fx, 0.6 * K.height * d / K.fy
            wall = trimesh.Trimesh([[-hw, -hh, -d], [hw, -hh, -d], [hw, hh, -d], [-hw, hh, -d]],
                                   [[0, 1, 2], [0, 2, 3]], process=False)
            mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.0, 0.0, 0.0, 1.0])
            self.scene.add(pyrender.Mesh.from_trimesh(wall, material=mat, smooth=False))

    def _upload_pose(self, pose: Pose | None, verts: np.ndarray | None = None) -> None:
        if verts is None:
            verts = self.model.posed_vertices(pose)
        verts = np.asarray(verts, np.float32)
        prim = self._hand_node.mesh.primitives[0] if self._hand_node is not None else None
        if prim is not None and prim._vaid is not None and self._gl is not None:
            # Update the uploaded vertex buffer in place (positions then colours, interleaved,
            # as pyrender lays it out) instead of building and uploading a new mesh each frame.
            self._interleaved[:, :3] = verts
            self._gl._platform.make_current()
            _GL.glBindBuffer(_GL.GL_ARRAY_BUFFER, prim._buffers[0])
            _GL.glBufferSubData(_GL.GL_ARRAY_BUFFER, 0, self._interleaved.nbytes, self._interleaved)
            _GL.glBindBuffer(_GL.GL_ARRAY_BUFFER, 0)
            return
        prim = pyrender.Primitive(positions=verts, indices=self._faces, color_0=self._colors)
        if self._hand_node is not None:
            self.scene.remove_node(self._hand_node)  # pyrender frees its buffers at the next render
        self._hand_node = self.scene.add(pyrender.Mesh([prim]))
        self._interleaved = np.ascontiguousarray(np.hstack([verts, self._colors]), dtype=np.float32)

    # ---- rendering
    def render(self, pose: Pose | None, with_points: bool = True,
               vertices: np.ndarray | None = None, window: tuple | None = None) -> Rendering:
        """Depth (mm), labels and point cloud of ``pose``.

        ``vertices`` (the model's posed skin, camera frame) may be given instead of a pose,
        when the caller already has them. ``window`` (u0, v0, width, height) renders only
        that part of the image (the images returned are of the window's size); see
        :func:`render_window`.
        """
        self._upload_pose(pose, vertices)
        K = self.intrinsics
        u0, v0, w, h = window or (0, 0, K.width, K.height)
        cam, gl = self._camera, self._gl
        cam.cx, cam.cy = K.cx + 0.5 - u0, K.cy + 0.5 - v0       # see pyrender_camera
        gl.viewport_width, gl.viewport_height = w, h
        color, depth = gl.render(self.scene, flags=self._flags)
        labels = ((color[..., 0].astype(np.uint16) + LABEL_STEP // 2) // LABEL_STEP).astype(np.uint8)
        depth_mm = (depth * 1000.0).astype(np.float32)
        if with_points and window is not None:
            raise ValueError("points are only given for whole-image renderings")
        if with_points:
            points, pixels = depth_to_points(depth_mm, self.intrinsics, mask=labels > 0)
        else:
            points, pixels = np.empty((0, 3)), np.empty((0, 2), dtype=int)
        return Rendering(depth_mm=depth_mm, labels=labels, points=points, pixels=pixels)

    def render_shaded(self, pose: Pose, colors: dict[int, tuple] | None = None,
                      supersample: int = 2) -> np.ndarray:
        """An RGB picture of ``pose`` lit from the camera, parts coloured (for docs and UI)."""
        import cv2

        colors = colors or PART_COLORS
        K = self.intrinsics
        big = Intrinsics(K.fx * supersample, K.fy * supersample, (K.cx + 0.5) * supersample - 0.5,
                         (K.cy + 0.5) * supersample - 0.5, K.width * supersample,
                         K.height * supersample)
        scene = pyrender.Scene(bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[0.25, 0.25, 0.25])
        scene.add(pyrender_camera(big))
        scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0), pose=np.eye(4))
        bones = self.model.forward(pose).bones
        for piece in self.model.pieces:
            rgb = np.asarray(colors.get(piece.label, (200, 200, 200)), float) / 255.0
            mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=[*rgb, 1.0], metallicFactor=0.0,
                                                     roughnessFactor=0.7)
            scene.add(pyrender.Mesh.from_trimesh(piece.mesh, material=mat, smooth=True),
                      pose=bones[piece.bone])
        if self._gl_shaded is None:
            self._gl_shaded = pyrender.OffscreenRenderer(big.width, big.height)
        self._gl_shaded.viewport_width, self._gl_shaded.viewport_height = big.width, big.height
        color, _ = self._gl_shaded.render(scene)
        return cv2.resize(color, (K.width, K.height), interpolation=cv2.INTER_AREA)

    def close(self) -> None:
        """Free this renderer's OpenGL context (other renderers keep working)."""
        for name in ("_gl", "_gl_shaded"):
            gl = getattr(self, name, None)
            if gl is not None:
                _delete_offscreen(gl)
                setattr(self, name, None)

    def __del__(self) -> None:
        # pyrender's own finalizer would eglTerminate the display every renderer shares
        try:
            self.close()
        except Exception:  # noqa: BLE001 - never raise from a finalizer
            pass

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _delete_offscreen(gl) -> None:
    """Like ``OffscreenRenderer.delete`` but without ``eglTerminate``: the EGL display is shared
    by every context of the process, and terminating it breaks the renderers still alive."""
    platform = gl._platform
    if platform is None:
        return
    if not hasattr(platform, "_egl_context"):
        gl.delete()
        return
    from OpenGL.EGL import eglDestroyContext

    platform.make_current()
    gl._renderer.delete()
    if platform._egl_context is not None:
        eglDestroyContext(platform._egl_display, platform._egl_context)
        platform._egl_context = None
    platform._egl_display = None   # so the platform's __del__ does not terminate it either
    gl._renderer = gl._platform = None


#: RGB colours of the part labels in pictures
PART_COLORS = {
    LABELS["palm"]: (230, 190, 160), LABELS["thumb"]: (228, 26, 28), LABELS["index"]: (255, 127, 0),
    LABELS["middle"]: (240, 200, 40), LABELS["ring"]: (77, 175, 74), LABELS["pinky"]: (55, 126, 184),
    LABELS["forearm"]: (160, 140, 130),
}
