"""Reading and writing depth recordings (the folder format of the design document).

A recording is a folder holding ``meta.json``, ``depth/NNNNNN.png`` (16-bit, one channel,
value * ``depth_unit_mm`` = mm along the optical axis, 0 = no reading) and optionally
``labels/NNNNNN.png`` (8-bit part labels), ``timestamps.csv`` (``frame,t``) and ``gt.jsonl``.
Every bad input raises :class:`RecordingError` with a one-line message naming the file.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from tracker.camera import Intrinsics

FORMAT, VERSION, HANDS = "hand-depth-recording", 1, ("right", "left", "unknown")
PNG_SIGNATURE, PNG_IEND = b"\x89PNG\r\n\x1a\n", b"\x00\x00\x00\x00IEND\xaeB`\x82"
FRAME_RE = re.compile(r"^(\d{6})\.png$")
OWN_FILES = ("meta.json", "depth", "labels", "gt.jsonl", "timestamps.csv")
META_KEYS = ("format", "version", "width", "height", "intrinsics", "depth_unit_mm", "fps", "hand", "source")


class RecordingError(Exception):
    """A bad recording; ``str(err)`` is one line, ``"<path>: <problem>"``."""

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        self.path, self.problem = Path(path), " ".join(str(problem).split())
        super().__init__(f"{self.path}: {self.problem}")


def _show(value: Any) -> str:
    """A short one-line rendering of a value for error messages."""
    text = json.dumps(value, default=repr)
    return text if len(text) <= 60 else text[:57] + "..."


def _field(d: dict, key: str, path: Path, kind: str, prefix: str = "") -> Any:
    """``d[key]`` checked to be of ``kind``: "int" / "pos" (positive), "num", "str" or "dict"."""
    if key not in d:
        raise RecordingError(path, f'missing field "{prefix}{key}"')
    v = d[key]
    if kind in ("str", "dict"):
        ok = isinstance(v, str if kind == "str" else dict)
    else:
        ok = isinstance(v, int if kind == "int" else (int, float)) and not isinstance(v, bool) \
            and math.isfinite(v) and (kind == "num" or v > 0)
    if not ok:
        want = {"int": "a positive integer", "pos": "a positive number", "num": "a number",
                "str": "a string", "dict": "an object"}[kind]
        raise RecordingError(path, f'field "{prefix}{key}" must be {want}, got {_show(v)}')
    return float(v) if kind in ("pos", "num") else v


@dataclass
class RecordingMeta:
    """The content of ``meta.json``; unknown top-level keys are kept in ``extra``."""

    width: int
    height: int
    intrinsics: Intrinsics
    depth_unit_mm: float = 1.0
    fps: float = 30.0
    hand: str = "unknown"
    source: str = "unknown"
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The JSON object written to ``meta.json``."""
        k = {key: float(v) for key, v in self.intrinsics.to_dict().items()}
        return {**self.extra, "format": FORMAT, "version": VERSION, "width": int(self.width),
                "height": int(self.height), "intrinsics": k, "depth_unit_mm": float(self.depth_unit_mm),
                "fps": float(self.fps), "hand": self.hand, "source": self.source}

    @classmethod
    def from_json(cls, d: Any, path: str | os.PathLike) -> "RecordingMeta":
        """Validate a parsed ``meta.json`` object; a RecordingError names ``path``."""
        path = Path(path)
        if not isinstance(d, dict):
            raise RecordingError(path, f"must hold a JSON object, got {_show(d)}")
        if _field(d, "format", path, "str") != FORMAT:
            raise RecordingError(path, f'field "format" must be "{FORMAT}", got {_show(d["format"])}')
        if _field(d, "version", path, "int") != VERSION:
            raise RecordingError(path, f'field "version" must be {VERSION}, got {_show(d["version"])}')
        w, h = _field(d, "width", path, "int"), _field(d, "height", path, "int")
        k = _field(d, "intrinsics", path, "dict")
        fx, fy, cx, cy = (_field(k, n, path, "pos" if n[0] == "f" else "num", "intrinsics.")
                          for n in ("fx", "fy", "cx", "cy"))
        unit, fps = _field(d, "depth_unit_mm", path, "pos"), _field(d, "fps", path, "pos")
        hand, source = _field(d, "hand", path, "str"), _field(d, "source", path, "str")
        if hand not in HANDS:
            raise RecordingError(path, f'field "hand" must be one of {", ".join(HANDS)}, got {_show(hand)}')
        return cls(w, h, Intrinsics(fx, fy, cx, cy, w, h), unit, fps, hand, source,
                   {k: v for k, v in d.items() if k not in META_KEYS})


def _read_bytes(path: Path, what: str) -> bytes:
    if not path.is_file():
        raise RecordingError(path, f"missing {what}" if not path.exists() else "not a file")
    try:
        return path.read_bytes()
    except OSError as e:
        raise RecordingError(path, f"cannot read ({e.strerror or e})") from None


def _read_lines(path: Path, what: str) -> list[str]:
    try:
        return _read_bytes(path, what).decode("utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise RecordingError(path, "not UTF-8 text") from None


def read_meta(path: str | os.PathLike) -> RecordingMeta:
    """Read and validate ``meta.json`` (``path`` is the file or the recording folder)."""
    path = Path(path) / "meta.json" if Path(path).is_dir() else Path(path)
    try:
        d = json.loads("\n".join(_read_lines(path, "meta.json")))
    except json.JSONDecodeError as e:
        raise RecordingError(path, f"malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    return RecordingMeta.from_json(d, path)


def _read_png(path: Path, dtype: type, width: int, height: int) -> np.ndarray:
    """A single-channel PNG of ``dtype`` and size ``width`` x ``height``; checked before decoding."""
    data, want = _read_bytes(path, "frame file"), "16-bit" if dtype == np.uint16 else "8-bit"
    if not data.startswith(PNG_SIGNATURE):
        raise RecordingError(path, "not a PNG file (bad signature)")
    if not data.endswith(PNG_IEND):
        raise RecordingError(path, "truncated PNG (no IEND chunk)")
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # no OpenCV warnings on stderr
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if img is None:
        raise RecordingError(path, "corrupt PNG (decoding failed)")
    if img.ndim != 2:
        raise RecordingError(path, f"colour PNG ({img.shape[2]} channels), expected {want} single-channel")
    if img.dtype != dtype:
        got = {np.dtype(np.uint8): "8-bit", np.dtype(np.uint16): "16-bit"}.get(img.dtype, str(img.dtype))
        raise RecordingError(path, f"{got} PNG, expected {want} single-channel")
    if img.shape != (height, width):
        raise RecordingError(path, f"image is {img.shape[1]}x{img.shape[0]}, meta.json says {width}x{height}")
    return img


def _frame_count(folder: Path, what: str) -> int:
    """Number of frames in ``folder``: files 000000.png .. N-1, no gaps, nothing else."""
    if not folder.is_dir():
        raise RecordingError(folder, f"missing {what} folder" if not folder.exists() else "not a folder")
    numbers = set()
    for p in folder.iterdir():
        m = FRAME_RE.match(p.name)
        if p.name.startswith("."):
            continue  # hidden files, e.g. a writer's temporary file
        if not m or not p.is_file():
            raise RecordingError(p, "unexpected entry (frame files must be named NNNNNN.png)")
        numbers.add(int(m.group(1)))
    if not numbers:
        raise RecordingError(folder, "no frames (expected 000000.png, 000001.png, ...)")
    missing = next(i for i in range(len(numbers) + 1) if i not in numbers)
    if missing < len(numbers):
        raise RecordingError(folder / f"{missing:06d}.png",
                             f"missing {what} frame file (frames go up to {max(numbers):06d}.png)")
    return len(numbers)


@dataclass
class Frame:
    """One frame: index, time (s), depth (mm, float32 (H, W)) and part labels (uint8 or None)."""

    index: int
    t: float
    depth_mm: np.ndarray
    labels: np.ndarray | None


class RecordingReader:
    """A recording folder, validated at open; frames are decoded on demand.

    Raises
    ------
    RecordingError
        If the folder, ``meta.json``, ``depth/`` or ``labels/`` are missing or invalid.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise RecordingError(self.path, "not a folder (a recording is a folder)" if self.path.exists()
                                 else "recording folder does not exist")
        self.meta = read_meta(self.path / "meta.json")
        self._n = _frame_count(self.path / "depth", "depth")
        self.has_labels = (self.path / "labels").exists()
        if self.has_labels and (n := _frame_count(self.path / "labels", "labels")) != self._n:
            raise RecordingError(self.path / "labels" / f"{min(n, self._n):06d}.png",
                                 f"{'missing' if n < self._n else 'extra'} labels frame file "
                                 f"({n} label frames, {self._n} depth frames)")
        self._timestamps: np.ndarray | None = None

    @property
    def intrinsics(self) -> Intrinsics:
        return self.meta.intrinsics

    def __len__(self) -> int:
        return self._n

    def _index(self, i: int) -> int:
        j = int(i) + self._n if int(i) < 0 else int(i)
        if not 0 <= j < self._n:
            raise IndexError(f"frame index {i} out of range for a recording of {self._n} frames")
        return j

    def _image(self, folder: str, i: int, dtype: type) -> np.ndarray:
        path = self.path / folder / f"{self._index(i):06d}.png"
        return _read_png(path, dtype, self.meta.width, self.meta.height)

    def depth_raw(self, i: int) -> np.ndarray:
        """The stored depth of frame ``i``, uint16 (H, W)."""
        return self._image("depth", i, np.uint16)

    def depth_mm(self, i: int) -> np.ndarray:
        """Depth of frame ``i`` in millimetres, float32 (H, W), 0 where there is no reading."""
        return self.depth_raw(i) * np.float32(self.meta.depth_unit_mm)

    def labels(self, i: int) -> np.ndarray | None:
        """Part labels of frame ``i``, uint8 (H, W), or None if the recording has none."""
        self._index(i)
        return self._image("labels", i, np.uint8) if self.has_labels else None

    @property
    def timestamps(self) -> np.ndarray:
        """Frame times in seconds, float64 (N,): from timestamps.csv if present, else i / fps."""
        if self._timestamps is None:
            p = self.path / "timestamps.csv"
            self._timestamps = self._read_timestamps(p) if p.exists() else np.arange(self._n) / self.meta.fps
        return self._timestamps

    def _read_timestamps(self, p: Path) -> np.ndarray:
        lines, t = _read_lines(p, "timestamps.csv"), []
        if not lines or lines[0].replace(" ", "") != "frame,t":
            raise RecordingError(p, 'line 1: header must be "frame,t"')
        for n, line in enumerate(lines[1:], start=2):
            parts = line.split(",")
            try:
                ok = len(parts) == 2 and int(parts[0]) == len(t) and math.isfinite(float(parts[1]))
            except ValueError:
                ok = False
            if not ok:
                raise RecordingError(p, f'line {n}: expected "{len(t)},<seconds>", got {_show(line)}')
            t.append(float(parts[1]))
        if len(t) != self._n:
            raise RecordingError(p, f"has {len(t)} rows for {self._n} frames")
        return np.asarray(t, dtype=np.float64)

    def ground_truth(self) -> list[dict] | None:
        """The objects of gt.jsonl (each with an int "frame"), or None if the file is absent."""
        p, out = self.path / "gt.jsonl", []
        if not p.exists():
            return None
        for n, line in enumerate(_read_lines(p, "gt.jsonl"), start=1):
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise RecordingError(p, f"line {n}: malformed JSON ({e.msg})") from None
            frame = obj.get("frame") if isinstance(obj, dict) else None
            if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < self._n:
                raise RecordingError(p, f'line {n}: expected an object with "frame" in 0..{self._n - 1}')
            out.append(obj)
        return out

    def frame(self, i: int) -> Frame:
        """Frame ``i`` with its time, depth (mm) and labels."""
        j = self._index(i)
        return Frame(j, float(self.timestamps[j]), self.depth_mm(j), self.labels(j))

    def __iter__(self) -> Iterator[Frame]:
        return (self.frame(i) for i in range(self._n))


class RecordingWriter:
    """Write a recording frame by frame; every file is flushed as soon as it is written.

    Parameters
    ----------
    path : folder to create; an existing non-empty folder is refused unless ``overwrite``.
    meta : RecordingMeta, written to meta.json at once.
    overwrite : bool
        Remove the recording's own files (meta.json, depth/, labels/, gt.jsonl,
        timestamps.csv) from an existing folder; nothing else in it is touched.
    """

    def __init__(self, path: str | os.PathLike, meta: RecordingMeta, overwrite: bool = False) -> None:
        self.path, self.meta, self.closed = Path(path), meta, False
        RecordingMeta.from_json(meta.to_json(), self.path / "meta.json")  # never write an invalid one
        if self.path.exists() and not self.path.is_dir():
            raise RecordingError(self.path, "exists and is not a folder")
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise RecordingError(self.path, "folder is not empty; refusing to overwrite it (ask for overwrite explicitly, e.g. --overwrite)")
            for p in (self.path / name for name in OWN_FILES):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink(missing_ok=True)
        (self.path / "depth").mkdir(parents=True, exist_ok=True)
        self._atomic(self.path / "meta.json", (json.dumps(meta.to_json(), indent=1) + "\n").encode())
        self._n, self._with_labels, self._with_t, self._files = 0, None, None, {}

    def __len__(self) -> int:
        return self._n

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _atomic(path: Path, data: bytes) -> None:
        """Write ``data`` to a temporary file beside ``path``, then rename it."""
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError as e:
            raise RecordingError(path, f"cannot write ({e.strerror or e})") from None

    def _append(self, name: str, line: str, header: str = "") -> None:
        if name not in self._files:
            self._files[name] = open(self.path / name, "w", encoding="utf-8")
            self._files[name].write(header)
        self._files[name].write(line + "\n")
        self._files[name].flush()

    def _check(self, a: Any, what: str, top: int | None = None) -> np.ndarray:
        """``a`` as an (H, W) array; if ``top``, as integers 0..top (uint16 or uint8)."""
        a, shape = np.asarray(a), (self.meta.height, self.meta.width)
        if a.shape != shape:
            raise ValueError(f"{what} has shape {a.shape}, expected (height, width) = {shape} from meta")
        if top is not None:
            if a.dtype.kind not in "ui" or (a.size and (a.min() < 0 or a.max() > top)):
                raise ValueError(f"{what} must be integers in 0..{top}, got {a.dtype} values")
            a = a.astype(np.uint16 if top > 255 else np.uint8)
        return a

    def _png(self, path: Path, img: np.ndarray) -> None:
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise RecordingError(path, "PNG encoding failed")
        self._atomic(path, buf.tobytes())

    def write(self, depth_mm: np.ndarray, labels: np.ndarray | None = None, gt: dict | None = None,
              t: float | None = None, *, raw: bool = False) -> int:
        """Append one frame and return its index.

        Parameters
        ----------
        depth_mm : (H, W) depth in mm (NaN / negative -> 0), or stored units if ``raw``.
        labels : (H, W) integer part labels 0..255; given for every frame or for none.
        gt : ground-truth dict, appended to gt.jsonl with ``"frame"`` set.
        t : time in seconds, appended to timestamps.csv; given for every frame or for none.
        raw : ``depth_mm`` is already in stored units (integers 0..65535).

        Raises
        ------
        ValueError
            On a wrong shape or type, or labels / t missing for some frames only.
        """
        if self.closed:
            raise ValueError("write() on a closed RecordingWriter")
        for given, seen, what in ((labels is not None, self._with_labels, "labels"),
                                  (t is not None, self._with_t, "t")):
            if seen is not None and seen != given:
                raise ValueError(f"{what} must be given for every frame or for none (frame {self._n})")
        d = self._check(depth_mm, "depth", 65535 if raw else None)
        if not raw:
            q = np.round(np.asarray(d, dtype=np.float64) / self.meta.depth_unit_mm)
            d = np.clip(np.nan_to_num(q, nan=0.0, posinf=65535.0, neginf=0.0), 0, 65535).astype(np.uint16)
        lab = None if labels is None else self._check(labels, "labels", 255)
        if gt is not None and not isinstance(gt, dict):
            raise ValueError(f"gt must be a dict, got {type(gt).__name__}")
        gt_line = None if gt is None else json.dumps({**gt, "frame": self._n})  # fails before any write
        name = f"{self._n:06d}.png"
        self._png(self.path / "depth" / name, d)
        if lab is not None:
            (self.path / "labels").mkdir(exist_ok=True)
            self._png(self.path / "labels" / name, lab)
        if gt_line is not None:
            self._append("gt.jsonl", gt_line)
        if t is not None:
            self._append("timestamps.csv", f"{self._n},{float(t)!r}", header="frame,t\n")
        self._with_labels, self._with_t, self._n = lab is not None, t is not None, self._n + 1
        return self._n - 1

    def close(self) -> None:
        """Close gt.jsonl and timestamps.csv; further writes are refused."""
        for f in self._files.values():
            f.close()
        self._files.clear()
        self.closed = True
