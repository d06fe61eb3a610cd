"""The ablation configs that need retraining (configs/ablation-*.yaml).

Each is configs/bundled.yaml with one change (the config loader has no includes): the tests
assert that the file and its loaded settings differ from the bundled ones in the ablated key
alone, then build the denoiser of the loaded settings, run a real forward and show the ablated
part absent, with the bundled model as the control that has it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from cc_motiongen.checkpoint.exported import export_model, load_model
from cc_motiongen.config import UNetConfig, load_settings, settings_to_dict
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.model.conditioning import AudioConditioner
from cc_motiongen.model.denoiser import AudioFreeDenoiser, build_denoiser
from cc_motiongen.model.unet import TemporalAttention, TemporalUNet
from diffusion_reference import guided_prediction

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
BUNDLED = CONFIGS / "bundled.yaml"
ABLATIONS = {  # file -> (ablated key, its value there)
    "ablation-no-attention.yaml": ("unet.attention_levels", []),
    "ablation-no-audio-conditioner.yaml": ("unet.conditioner", "none"),
}
MOTION, AUDIO, FRAMES = 25, 163, 32


def _flat(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in doc.items():
        name = f"{prefix}{key}"
        out |= _flat(value, name + ".") if isinstance(value, dict) else {name: value}
    return out


def _differences(a: dict[str, Any], b: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    fa, fb = _flat(a), _flat(b)
    return {k: (fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)}


def _unet(path: Path) -> UNetConfig:
    return load_settings(path, device="cpu").unet


def _forward(model: torch.nn.Module, audio: torch.Tensor | None, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(2, MOTION, FRAMES, generator=gen)
    with torch.no_grad():
        return model(x, torch.tensor([3, 40]), audio)


def _audio(seed: int) -> torch.Tensor:
    return torch.randn(2, AUDIO, FRAMES, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("name", sorted(ABLATIONS))
def test_an_ablation_differs_from_bundled_in_the_ablated_key_alone(name: str) -> None:
    key, value = ABLATIONS[name]
    raw = _differences(
        yaml.safe_load(BUNDLED.read_text()), yaml.safe_load((CONFIGS / name).read_text())
    )
    assert list(raw) == [key] and raw[key][1] == value
    loaded = _differences(
        settings_to_dict(load_settings(BUNDLED)), settings_to_dict(load_settings(CONFIGS / name))
    )
    assert list(loaded) == [key] and loaded[key][1] == value


def test_no_attention_builds_a_unet_without_attention_that_runs() -> None:
    bundled = build_denoiser(_unet(BUNDLED)).eval()
    ablated = build_denoiser(_unet(CONFIGS / "ablation-no-attention.yaml")).eval()
    assert any(isinstance(m, TemporalAttention) for m in bundled.modules())  # the control
    assert not any(isinstance(m, TemporalAttention) for m in ablated.modules())
    out = _forward(ablated, _audio(1))
    assert out.shape == (2, MOTION, FRAMES) and torch.isfinite(out).all()
    # everything but attention is the bundled architecture: same parameters minus attention's
    names = {n for n, _ in bundled.named_parameters() if ".attention." not in n}
    assert {n for n, _ in ablated.named_parameters()} == names


def test_no_audio_conditioner_has_no_audio_path_and_ignores_audio() -> None:
    bundled = build_denoiser(_unet(BUNDLED)).eval()
    config = _unet(CONFIGS / "ablation-no-audio-conditioner.yaml")
    ablated = build_denoiser(config).eval()
    assert isinstance(ablated, AudioFreeDenoiser)
    assert config.audio_channels == AUDIO  # the sampler still featurises with the data's width
    assert not any(isinstance(m, AudioConditioner) for m in ablated.modules())
    unet = ablated.unet
    assert isinstance(unet, TemporalUNet) and isinstance(bundled, TemporalUNet)
    assert unet.input_proj.weight.shape[1] == MOTION  # motion alone enters the network
    assert bundled.input_proj.weight.shape[1] == MOTION + AUDIO
    out = _forward(ablated, _audio(1))
    assert out.shape == (2, MOTION, FRAMES) and torch.isfinite(out).all()
    assert torch.equal(out, _forward(ablated, _audio(2)))
    assert torch.equal(out, _forward(ablated, None))
    assert not torch.equal(_forward(bundled, _audio(1)), _forward(bundled, _audio(2)))  # control


def test_an_audio_free_model_exports_loads_and_samples_with_guidance(tmp_path: Path) -> None:
    settings = load_settings(CONFIGS / "ablation-no-audio-conditioner.yaml", device="cpu")
    torch.manual_seed(0)
    model = build_denoiser(settings.unet).eval()
    norm = Normalizer(np.zeros(MOTION), np.ones(MOTION), np.zeros(AUDIO), np.ones(AUDIO))
    folder = export_model(
        tmp_path / "model",
        weights=model.state_dict(),
        settings=settings_to_dict(settings),
        normalizer=norm.to_dict(),
        step=1,
    )
    loaded = load_model(folder)
    assert isinstance(loaded.denoiser, AudioFreeDenoiser)
    x = torch.randn(3, MOTION, FRAMES, generator=torch.Generator().manual_seed(5))
    guided = guided_prediction(loaded.denoiser, x, 10, _audio(1)[:1], guidance_scale=2.5)
    plain = guided_prediction(loaded.denoiser, x, 10, None, guidance_scale=2.5)
    assert torch.allclose(guided, plain, atol=1e-6)  # guidance has nothing to amplify
    assert torch.equal(guided, guided_prediction(model, x, 10, _audio(1)[:1], 2.5))
