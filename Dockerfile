FROM python:3.11-slim-bookworm

# System libraries: the same set as scripts/apt-packages.txt (tests/test_setup.py checks it).
# EGL offscreen rendering for pyrender, PortAudio for sounddevice, libusb for pyrealsense2.
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        libegl1 \
        libegl-mesa0 \
        libgl1-mesa-dri \
        libgbm1 \
        libportaudio2 \
        libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 --shell /bin/bash app

ENV PYOPENGL_PLATFORM=egl \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

USER app
WORKDIR /home/app/src
COPY --chown=app:app . .

# The same set-up as the README's ./run.sh: .venv + pip install -e . (system packages are
# already present, so setup.sh only checks them).
RUN scripts/setup.sh

EXPOSE 8080
CMD [".venv/bin/python", "-m", "app", "--host", "0.0.0.0", "--port", "8080"]
