"""Cost of the in-loop contract projection (model/projection.py) as a share of sampling time.

Prints JSON lines: the device, then ``sampling_off_s`` (DDIM with the x0 clamp only, the
sampler's hook when ``sampling.project_x0`` is false), ``sampling_on_s`` (clamp + projection at
every step, the default), ``projection_s`` (the projection alone, called ``--steps`` times on
the same ``(N, 25, F)`` batch) and ``share = projection_s / sampling_off_s`` (target < 0.03)
and ``ratio_on_off``. The denoiser is the bundled model; its audio condition is random (the time
does not depend on it). Run:
``python benchmarks/bench_projection.py [--candidates 16 --steps 50 --frames 256 --device cpu]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

import cc_motiongen
from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.device import capabilities
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import MotionDim

BUNDLED = Path(cc_motiongen.__file__).parent / "assets" / "model"
TEMPO = 120.0


def timed(fn) -> float:
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    start = time.perf_counter()
    fn()
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities(args.device).describe()}))
    loaded = load_model(BUNDLED, device=args.device)
    sampler = SpeculativeSampler.from_model(loaded)
    n, frames, steps = args.candidates, args.frames, args.steps
    width = loaded.settings.unet.audio_channels
    audio = torch.randn(1, width, frames, generator=torch.Generator().manual_seed(0))
    audio = audio.to(args.device)
    seeds = list(range(n))
    cfg = {
        flag: sampler.sampling.model_copy(update={"steps": steps, "project_x0": flag})
        for flag in (False, True)
    }
    sampler.draw(audio, None, seeds[:2], frames, cfg[True], tempo=TEMPO)  # warm-up
    off = timed(lambda: sampler.draw(audio, None, seeds, frames, cfg[False], tempo=TEMPO))
    on = timed(lambda: sampler.draw(audio, None, seeds, frames, cfg[True], tempo=TEMPO))
    hook = sampler.projection.normalised(frames, loaded.settings.motion.fps, TEMPO)
    x0 = torch.randn(n, MotionDim.CHANNELS, frames, device=args.device)
    with torch.inference_mode():
        hook(x0)  # the linear maps are built once per (frames, fps, device)
        alone = timed(lambda: [hook(x0) for _ in range(steps)])
    print(
        json.dumps(
            {
                "candidates": n,
                "steps": steps,
                "frames": frames,
                "sampling_off_s": round(off, 3),
                "sampling_on_s": round(on, 3),
                "projection_s": round(alone, 4),
                "share": round(alone / off, 4),
                "ratio_on_off": round(on / off, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
