import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
sys.path.insert(0, str(ROOT))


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
