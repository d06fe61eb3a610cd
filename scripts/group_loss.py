"""The x0 error of a model per channel group and noise level, on phrases with ground truth.

    python scripts/group_loss.py MODEL CORPUS [--phrases N]

For each phrase of CORPUS (the on-disk format), prepared as the model was trained (its
``data`` section: frames, floor frame) and normalised with its normaliser, the clean motion is
noised at fixed steps t, and the model's x0 estimate (guidance off, the audio given) compared
with it: the mean squared error per channel group in normalised units (1.0: no better than the
channel's mean), printed per t; then how far the estimate's mean root x moves when the whole input
phrase is moved along x by 1 m (1.0: the estimate follows where the dancer is; 0: it ignores it).
A diagnostic of what the model has learned, not a metric.
"""

from __future__ import annotations

import argparse

import torch

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.data.dataset import PhraseDataset
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.inference.generation import resolve_model
from cc_motiongen.types import MotionDim

STEPS = (50, 200, 500, 800, 950)
GROUPS = ("position", "velocity", "quaternion", "angular_velocity", "tension", "momentum")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("corpus")
    parser.add_argument("--phrases", type=int, default=24)
    args = parser.parse_args()
    torch.set_num_threads(2)
    loaded = load_model(resolve_model(args.model))
    s = loaded.settings
    loader = PhraseLoader(args.corpus, s.audio, s.data, s.motion)
    data = s.data.model_copy(update={"cache": "none"})
    dataset = PhraseDataset(loader, data, loaded.normalizer)
    n = min(args.phrases, len(dataset))
    items = [dataset[i] for i in range(n)]
    x0 = torch.stack([it["motion"] for it in items])
    audio = torch.stack([it["audio"] for it in items])
    gen = torch.Generator().manual_seed(0)
    print(f"{args.model}: {n} phrases; MSE of the x0 estimate per group (normalised units)")
    print("t     " + " ".join(f"{g:>16s}" for g in GROUPS))
    for step in STEPS:
        t = torch.full((n,), step, dtype=torch.long)
        noise = torch.randn(x0.shape, generator=gen)
        with torch.no_grad():
            x_t = loaded.diffusion.q_sample(x0, t, noise)
            out = loaded.denoiser(x_t, t, audio, None).float()
            pred = loaded.diffusion.predict_x0(out, x_t, t)
        err = (pred - x0).square()
        row = [float(err[:, MotionDim.GROUPS[g]].mean()) for g in GROUPS]
        print(f"{step:<5d} " + " ".join(f"{v:16.3f}" for v in row))
    std = float(loaded.normalizer.motion_std[0])
    for step in STEPS[:3]:
        t = torch.full((n,), step, dtype=torch.long)
        noise = torch.randn(x0.shape, generator=gen)
        means = []
        for shift in (-0.5, 0.5):  # metres along x, the whole phrase
            moved = x0.clone()
            moved[:, 0] += shift / std
            with torch.no_grad():
                x_t = loaded.diffusion.q_sample(moved, t, noise)
                out = loaded.denoiser(x_t, t, audio, None).float()
                means.append(loaded.diffusion.predict_x0(out, x_t, t)[:, 0].mean() * std)
        follow = float(means[1] - means[0])
        print(f"t={step}: the x0 estimate's mean x moves {follow:.3f} m per metre the input moves")


if __name__ == "__main__":
    main()
