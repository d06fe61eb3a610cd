"""Exported models: export, re-export, load_model's sources, typed result, refusal of pickles."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from checkpoint_records import Planted, rewrite_manifest

from cc_motiongen.checkpoint.exported import export_model, load_model
from cc_motiongen.checkpoint.folder import verify_folder
from cc_motiongen.config import Settings, load_settings, settings_to_dict
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import CheckpointError
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion


def _export_tiny(folder: Path) -> torch.nn.Module:
    settings = load_settings(
        unet={"base_channels": 8, "channel_mults": [1], "attention_levels": [], "norm_groups": 4}
    )
    torch.manual_seed(0)
    denoiser = build_denoiser(settings.unet)
    norm = Normalizer(np.zeros(25), np.ones(25), np.zeros(163), np.ones(163))
    export_model(
        folder,
        weights=denoiser.state_dict(),
        settings=settings_to_dict(settings),
        normalizer=norm.to_dict(),
        step=4,
    )
    return denoiser


def test_exported_model_loads_and_a_re_export_replaces_it(tmp_path: Path) -> None:
    folder = tmp_path / "run" / "model"
    _export_tiny(folder)
    denoiser = _export_tiny(folder)  # the second export replaces the first atomically
    loaded = load_model(tmp_path / "run")
    assert loaded.step == 4 and loaded.source == folder
    for key, value in denoiser.state_dict().items():
        assert torch.equal(loaded.denoiser.state_dict()[key], value)
    assert sorted(p.name for p in folder.parent.iterdir()) == ["model"]


@pytest.mark.parametrize("manifest_too", [False, True])
def test_load_model_refuses_a_planted_pickle(tmp_path: Path, manifest_too: bool) -> None:
    folder = tmp_path / "model"
    _export_tiny(folder)
    target = tmp_path / "pwned"
    (folder / "model.safetensors").write_bytes(pickle.dumps(Planted(target)))
    if manifest_too:
        rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_model(folder)
    assert not target.exists()


def test_load_model_explains_what_it_looked_for(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no model found"):
        load_model(tmp_path)


def test_the_bundled_model_loads_unchanged_with_its_manifest_hashes() -> None:
    manifest = verify_folder(BUNDLED_MODEL)  # every SHA-256 of the shipped folder still holds
    loaded = load_model(BUNDLED_MODEL)
    assert isinstance(loaded.diffusion, GaussianDiffusion)
    assert isinstance(loaded.settings, Settings) and isinstance(loaded.normalizer, Normalizer)
    assert loaded.step == manifest["step"] and loaded.source == BUNDLED_MODEL
    assert not loaded.denoiser.training  # ready for sampling
    assert loaded.normalizer.motion_mean.shape == (25,)
