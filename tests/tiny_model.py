"""The one tiny model of the tests: its denoiser (:data:`TINY_UNET`), the tiny settings the
training tests train it with (:data:`TINY`, written as a config file by :func:`write_config`),
and a model trained on the built-in corpus for the end-to-end inference and command tests
(:func:`make_tiny_run`, the session fixture ``tiny_run`` of tests/conftest.py).

The inference model is trained in the test session, in a few seconds, with the real data layer,
denoiser, diffusion loss and checkpoint export (no trainer import, so these tests pin inference
alone): a few AdamW steps on every phrase of two synthetic tracks, exported as ``RUN/model/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

TRAIN_STEPS = 30
TINY_UNET: dict[str, Any] = {
    "base_channels": 8,
    "channel_mults": [1, 2],
    "attention_levels": [1],
    "attention_heads": 2,
    "norm_groups": 4,
    "time_embed_dim": 16,
}
TINY: dict[str, Any] = {
    "device": "cpu",
    "unet": {**TINY_UNET, "dropout": 0.1},  # dropout: the global torch RNG matters on resume
    "diffusion": {"timesteps": 50},
    "data": {"target_frames": 16, "val_fraction": 0.25},
    "sampling": {"steps": 4, "guidance_scale": 1.5},
    "training": {
        "batch_size": 2,
        "warmup_steps": 3,
        "lr": 1e-3,
        "cond_dropout": 0.3,
        "seed": 11,
    },
    "run": {
        "max_steps": 12,
        "checkpoint_every": 3,
        "keep_last": 3,
        "log_every": 1,
        "val_every": 4,
        "sample_every": 6,
    },
}


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra``'s keys replaced, section by section."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and key in out else value
    return out


def write_config(path: Path, **sections: Any) -> Path:
    """The tiny settings with ``sections`` merged in, as a YAML config file."""
    path.write_text(yaml.safe_dump(deep_merge(TINY, sections)))
    return path


@dataclass(frozen=True)
class TinyRun:
    corpus: Path  # the built-in corpus root
    run: Path  # a run folder holding model/
    phrase: Path  # one stored phrase (.audio.npz) of the corpus

    @property
    def model(self) -> Path:
        return self.run / "model"


def train_tiny_model(corpus: Path, run: Path) -> Path:
    from cc_motiongen.checkpoint.exported import export_model
    from cc_motiongen.checkpoint.tensors import unwrapped_state
    from cc_motiongen.config import load_settings, settings_to_dict
    from cc_motiongen.data.dataset import PhraseDataset, collate_phrases
    from cc_motiongen.data.loader import PhraseLoader
    from cc_motiongen.data.normalize import Normalizer
    from cc_motiongen.model.denoiser import build_denoiser
    from cc_motiongen.model.diffusion import GaussianDiffusion

    settings = load_settings(
        unet=TINY_UNET, diffusion={"timesteps": 100}, data={"target_frames": 64}
    )
    loader = PhraseLoader(corpus, settings.audio, settings.data, settings.motion)
    dataset = PhraseDataset(loader, settings.data)
    normalizer = Normalizer.compute(dataset)
    dataset = dataset.with_normalizer(normalizer)
    batch = collate_phrases([dataset[i] for i in range(len(dataset))])
    torch.manual_seed(0)
    model = build_denoiser(settings.unet)
    diffusion = GaussianDiffusion(settings.diffusion)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)
    x_start, audio = batch["motion"], batch["audio"]
    for _ in range(TRAIN_STEPS):
        t = torch.randint(0, settings.diffusion.timesteps, (x_start.shape[0],))
        loss = diffusion.training_losses(model, x_start, t, torch.randn_like(x_start), audio).loss
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return export_model(
        run / "model",
        weights=unwrapped_state(model),
        settings=settings_to_dict(settings),
        normalizer=normalizer.to_dict(),
        step=TRAIN_STEPS,
    )


def make_tiny_run(root: Path) -> TinyRun:
    """Synthesise two tracks of the built-in corpus under ``root`` and train the model."""
    from cc_motiongen.config import AudioConfig, MotionConfig
    from cc_motiongen.data.synthetic import synth_corpus

    corpus = root / "corpus"
    synth_corpus(corpus, AudioConfig(), MotionConfig(), tracks=2, duration=12.0, progress=False)
    train_tiny_model(corpus, root / "run")
    phrases = sorted(corpus.glob("synth-0000/p*.audio.npz"))
    return TinyRun(corpus=corpus, run=root / "run", phrase=phrases[1])
