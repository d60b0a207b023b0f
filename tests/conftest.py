import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the real recordings the project tests on, copied into the repository (assets/real)
REAL_DATA = ROOT / "assets" / "real"
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
sys.path.insert(0, str(ROOT))


def one_line_error(res, *words):
    """A CLI run failed with one line on stderr (no traceback) holding every word."""
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="session")
def K():
    from tracker.camera import Intrinsics

    return Intrinsics.kinect_qvga()


@pytest.fixture(scope="session")
def renderer(K):
    from tracker.render import Renderer

    r = Renderer(K)
    yield r
    r.close()
