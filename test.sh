#!/usr/bin/env bash
# Set up everything (scripts/setup.sh, with the test extras), then run the whole test suite.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
scripts/setup.sh test
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-egl}"
exec .venv/bin/python -m pytest -q "$@"
