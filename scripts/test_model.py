"""Smoke-test a trained model: sample, then check finiteness and shape.

Loads an exported model (``RUN/model``), a checkpoint folder or a run folder with
:func:`cc_motiongen.checkpoint.exported.load_model`, draws a few unconditional DDIM candidates
and prints one JSON line; the exit status is 0 when every value is finite and the shape is right::

    python scripts/test_model.py RUN [--frames 64] [--candidates 2] [--steps 10] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import torch

from cc_motiongen.checkpoint.exported import load_model


def check_model(path: str, frames: int, candidates: int, steps: int, seed: int) -> dict[str, Any]:
    """Sample ``candidates`` motions of ``frames`` frames and report shape and finiteness."""
    loaded = load_model(path)
    unet = loaded.settings.unet
    shape = (candidates, unet.motion_channels, frames)
    audio = torch.zeros(candidates, unet.audio_channels, frames)  # the unconditional branch
    gens = [torch.Generator().manual_seed(seed + k) for k in range(candidates)]
    with torch.no_grad():
        x = loaded.diffusion.sample(
            loaded.denoiser, shape, audio=audio, generators=gens, steps=steps, eta=0.0,
            guidance_scale=1.0, clip=None,
        )  # fmt: skip
    motion = loaded.normalizer.denormalize_motion(x)  # (N, 25, F) physical units
    finite = bool(torch.isfinite(motion).all())
    return {
        "ok": finite and tuple(motion.shape) == shape,
        "finite": finite,
        "shape": list(motion.shape),
        "expected_shape": list(shape),
        "abs_max": float(motion.abs().max()) if finite else None,
        "step": loaded.step,
        "source": str(loaded.source),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="RUN, RUN/model or RUN/checkpoints/step-XXXXXXXX")
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--candidates", type=int, default=2)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    report = check_model(args.model, args.frames, args.candidates, args.steps, args.seed)
    print(json.dumps(report))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
