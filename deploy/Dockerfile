# Training image of CC-MotionGen for Cloud Run Jobs with one GPU (docs/cloud.md).
# Build from the repository root:  docker build -f deploy/Dockerfile -t IMAGE .
#
# Base: python:3.11-slim plus a CUDA build of PyTorch. The CUDA wheels of torch bring their own
# CUDA runtime, cuDNN, cuBLAS and NCCL (the nvidia-* wheels), so the CUDA user-space libraries
# always match the torch build; the host supplies only the driver (Cloud Run mounts it). A
# nvidia/cuda runtime base would ship a second, unused copy of those libraries (~3 GB) and
# Ubuntu's Python 3.10/3.12 instead of the Python 3.11 that CI tests. cu128 wheels run on the
# L4's 535 driver (CUDA 12.x minor-version compatibility) and support the RTX PRO 6000
# (Blackwell, driver 580); cu130 would need driver 580 everywhere.
FROM python:3.11-slim-bookworm

# torch is the only dependency installed apart from requirements/runtime.txt: the same version
# as scripts/setup.sh installs for CI (a CPU build there, a CUDA build here).
ARG TORCH_VERSION=2.13.0
ARG TORCH_CUDA=cu128

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH \
    NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,utility

# Audio decoding (soundfile needs libsndfile; librosa/audioread fall back to ffmpeg for MP3 and
# other containers) and tini, a minimal init that forwards signals and reaps worker processes.
RUN apt-get update \
    && apt-get install -y --no-install-recommends ffmpeg libsndfile1 tini \
    && rm -rf /var/lib/apt/lists/*

RUN groupadd --system --gid 10001 ccmg \
    && useradd --system --uid 10001 --gid ccmg --create-home --home-dir /home/ccmg \
        --shell /usr/sbin/nologin ccmg

# Layers from the least to the most often changed: torch, the pinned dependencies, the source.
RUN python -m venv "$VIRTUAL_ENV" \
    && pip install --no-cache-dir "torch==${TORCH_VERSION}" \
        --index-url "https://download.pytorch.org/whl/${TORCH_CUDA}"

COPY requirements/runtime.txt /tmp/requirements/runtime.txt
RUN pip install --no-cache-dir -r /tmp/requirements/runtime.txt

# Only what the wheel is built from: pyproject.toml and src/ (the README is optional metadata).
# --no-deps: every dependency is already installed from the pinned file above; pip check then
# fails the build if torch's own requirements and the pinned set disagree.
WORKDIR /tmp/build
COPY pyproject.toml ./
COPY src ./src
RUN pip install --no-cache-dir --no-deps --no-build-isolation . \
    && pip check \
    && rm -rf /tmp/build/build /tmp/build/src/*.egg-info

COPY deploy/entrypoint.sh /usr/local/bin/ccmg-entrypoint
RUN chmod 0755 /usr/local/bin/ccmg-entrypoint

# Read by the entrypoint and the settings loader; deploy-training.sh / cloudbuild-training.yaml
# set them on the Cloud Run Job. Empty values count as unset (see deploy/entrypoint.sh).
ENV CCMG_DATA_URL="" \
    CCMG_RUN_DIR=/home/ccmg/run \
    CCMG_CLOUD__GCS_BUCKET="" \
    CCMG_CLOUD__GCS_PREFIX=cc-motiongen \
    CCMG_DEVICE=cuda

USER 10001:10001
WORKDIR /home/ccmg

# Exec form, no shell in between: tini is PID 1 and forwards SIGTERM to the trainer, which the
# entrypoint exec's into, so the trainer checkpoints before Cloud Run stops the task.
ENTRYPOINT ["/usr/bin/tini", "--", "/usr/local/bin/ccmg-entrypoint"]
