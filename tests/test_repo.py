"""The repository is self-contained: the README's links resolve inside it, nothing reads
``../shared``, and docs/conventions.md names every key and label the code uses."""

import re
import subprocess
from pathlib import Path

import pytest

from .conftest import ROOT

LINK_RE = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def tracked_text_files() -> list[Path]:
    try:
        names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    suffixes = {".py", ".md", ".sh", ".txt", ".toml", ".json", ""}
    return [ROOT / n for n in names if Path(n).suffix in suffixes and (ROOT / n).is_file()
            and (ROOT / n).stat().st_size < 2_000_000]


def test_every_readme_link_resolves_inside_the_repository():
    text = (ROOT / "README.md").read_text()
    links = LINK_RE.findall(text)
    assert len(links) > 10
    for link in links:
        if re.match(r"[a-z]+://", link):
            continue
        path, _, anchor = link.partition("#")
        target = (ROOT / (path or "README.md")).resolve()      # "#section": the README's own
        assert target.is_relative_to(ROOT.resolve()), f"README links outside the repository: {link}"
        assert target.exists(), f"README links to a missing file: {link}"
        if anchor:
            headings = {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
                        for h in re.findall(r"^#+ (.+)$", target.read_text(), re.M)}
            assert anchor in headings, f"README links to a missing section: {link}"


def test_nothing_reads_outside_the_repository():
    outside, design = [], []
    for p in tracked_text_files():
        text, rel = p.read_text(errors="replace"), str(p.relative_to(ROOT))
        if p.name != "test_repo.py" and "../shared" in text:
            outside.append(rel)
        if p.name != "test_repo.py" and "DESIGN.md" in text:
            design.append(rel)
    assert outside == [] and design == []


def test_the_conventions_name_every_key_and_label_of_the_code():
    from tracker.camera import Intrinsics
    from tracker.io import RecordingMeta
    from tracker.model import ANGLE_NAMES, JOINT_NAMES, LABELS
    from tracker.pipeline import HandState

    doc = (ROOT / "docs" / "conventions.md").read_text()
    for name in ANGLE_NAMES:
        finger, _, joint = name.partition("_")
        assert f"`{name}`" in doc or (finger != "thumb" and f"`<finger>_{joint}`" in doc), name
    for part, value in LABELS.items():
        assert f"{value} {part}" in doc, part
    for joint in JOINT_NAMES:
        finger, _, j = joint.partition("_")
        assert joint in doc or f"`_{j}`" in doc or f"`<finger>_{j}`" in doc, joint
    meta = RecordingMeta(320, 240, Intrinsics.kinect_qvga()).to_json()
    for key in [*meta, *meta["intrinsics"], "recorded_from", "dropped_frames", "drops", "complete", "stopped_by"]:
        assert f'"{key}"' in doc or f"`{key}`" in doc, key
    for key in HandState(frame=0, t=0.0, hand_found=False).to_json():
        assert f'"{key}"' in doc, key
    for key in ("fit", "hand_shape", "data_to_model_mm", "model_to_data", "wrist_flex", "wrist_dev"):
        assert key in doc, key
