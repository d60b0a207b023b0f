#!/usr/bin/env bash
# Set up everything (scripts/setup.sh), then run the main job.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/setup.sh
# No display on servers/CI: pyrender renders offscreen through EGL unless told otherwise.
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
# The main job: the water-oscillator instrument in the browser (python -m app --help).
exec .venv/bin/python -m app "$@"
