"""The training run's periodic checks: the validation loss on held-out
tracks and a short sampling smoke check with the EMA weights.

Both draw from fixed keys (:func:`cc_motiongen.training.data_order.validation_keys`) and private
generators, never from the global torch RNG, so running them leaves an exact resume intact.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset

from cc_motiongen.config import SamplingConfig
from cc_motiongen.device import autocast
from cc_motiongen.errors import CCMGError
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.model.guidance import sampling_scales
from cc_motiongen.training.data_order import STREAM_SAMPLING, sample_seed, validation_keys
from cc_motiongen.training.train_data import collate_draws

SAMPLE_CHECK_STEPS = 10  # DDIM steps of the smoke sample (enough to exercise the sampler)
SAMPLE_CHECK_BATCH = 2


class SampleCheckError(CCMGError):
    """The sampling smoke check produced a non-finite value or a wrong shape."""


@torch.no_grad()
def validation_loss(
    module: torch.nn.Module,
    diffusion: GaussianDiffusion,
    loader: DataLoader,
    device: torch.device,
    amp: torch.dtype | None,
) -> float:
    """Mean diffusion loss of ``module`` over ``loader`` (the same draws every time)."""
    was_training = module.training
    module.eval()
    total, count = 0.0, 0
    for batch in loader:
        x_start, audio = batch["motion"].to(device), batch["audio"].to(device)
        t, noise = batch["t"].to(device), batch["noise"].to(device)
        with autocast(amp or torch.float32, device.type):
            out = diffusion.training_losses(module, x_start, t, noise, audio)
        total += float(out.loss) * int(t.shape[0])
        count += int(t.shape[0])
    module.train(was_training)
    return total / max(1, count)


@torch.no_grad()
def sample_check(
    module: torch.nn.Module,
    diffusion: GaussianDiffusion,
    source: Dataset,
    sampling: SamplingConfig,
    *,
    seed: int,
    step: int,
    device: torch.device,
    run_dir: Path,
) -> float:
    """A short DDIM sample of ``module``: its largest |value|, or a :class:`SampleCheckError`
    when it is not finite or not of the data's shape."""
    keys = validation_keys(min(SAMPLE_CHECK_BATCH, len(source)), seed)  # type: ignore[arg-type]
    batch = collate_draws([source[k] for k in keys])
    audio = batch["audio"].to(device)
    shape = tuple(batch["motion"].shape)
    gens = [
        torch.Generator(device).manual_seed(sample_seed(seed, STREAM_SAMPLING, step, k))
        for k in range(shape[0])
    ]
    x = diffusion.sample(
        module,
        shape,
        audio=audio,
        generators=gens,
        steps=min(sampling.steps, SAMPLE_CHECK_STEPS),
        eta=sampling.eta,
        guidance_scale=sampling_scales(sampling),
        clip=None,
    )
    if tuple(x.shape) != shape:
        raise SampleCheckError("sample has the wrong shape", expected=shape, found=x.shape)
    if not torch.isfinite(x).all():
        raise SampleCheckError(
            f"sample at optimizer step {step} has non-finite values",
            file=run_dir,
            expected="finite values",
        )
    return float(x.abs().max())
