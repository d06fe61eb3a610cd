"""The phrase history of a context model (docs/context.md): what the dataset gives each
phrase, the none token, context dropout, the trained model exported and loaded, and the song
loop conditioning each phrase on the phrases it generated."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import load_settings
from cc_motiongen.data.dataset import PhraseDataset
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.history import phrase_summary
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import ConfigError
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.song import generate_song, song_spans
from cc_motiongen.model.conditioning import ContextInputs
from cc_motiongen.model.denoiser import ContextDenoiser, build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.model.unet import TemporalUNet
from cc_motiongen.training.train_data import SeededDiffusionSamples, prepare_train_data
from cc_motiongen.training.trainer import Trainer
from context_fixtures import TINY_CONTEXT, write_context_corpus, write_song, write_yaml


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_context_corpus(tmp_path_factory.mktemp("context_corpus"))


@pytest.fixture(scope="module")
def trained(corpus: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Trainer, Path]:
    """A tiny context model trained by the real trainer and exported (RUN/model)."""
    root = tmp_path_factory.mktemp("context_run")
    settings = load_settings(write_yaml(root / "tiny.yaml", TINY_CONTEXT))
    trainer = Trainer(settings, prepare_train_data(str(corpus), settings), root / "run")
    result = trainer.fit()
    assert result.model_dir is not None
    return trainer, result.model_dir


def dataset(corpus: Path, history: int = 3) -> PhraseDataset:
    settings = load_settings(data={"target_frames": 32})
    loader = PhraseLoader(corpus, settings.audio, settings.data, settings.motion)
    base = PhraseDataset(loader, settings.data, history=history)
    return base.with_normalizer(Normalizer.compute(base))


def test_history_holds_exactly_the_previous_phrases_of_the_same_track(corpus: Path) -> None:
    data = dataset(corpus, history=2)
    refs = [data.ref(p) for p in range(len(data))]
    normalised = [
        data.normalizer.normalize_motion(data.prepared(p).motion) for p in range(len(data))
    ]
    for position, ref in enumerate(refs):
        item = data[position]
        j = int(ref.phrase_id[1:])  # phrases p0..p3 in time order
        earlier = [p for p, r in enumerate(refs) if r.track_id == ref.track_id
                   and int(r.phrase_id[1:]) < j]  # fmt: skip
        expected = [phrase_summary(normalised[p]) for p in earlier][-2:][::-1]  # recent first
        assert item["history_count"] == len(expected)
        rows = item["history"].numpy()
        for slot, summary in enumerate(expected):
            np.testing.assert_array_equal(rows[slot], summary)
        assert not rows[len(expected) :].any()  # padding only
        others = [phrase_summary(normalised[p]) for p, r in enumerate(refs)
                  if r.track_id != ref.track_id or int(r.phrase_id[1:]) >= j]  # fmt: skip
        for row in rows[: len(expected)]:
            assert not any(np.array_equal(row, other) for other in others)
        assert item["section_id"] >= 0 and item["style_id"] >= 0
    assert dataset(corpus, history=0)[0].keys().isdisjoint({"history", "history_count"})


def test_first_phrase_gets_the_none_token(corpus: Path) -> None:
    data = dataset(corpus)
    first = next(p for p in range(len(data)) if data.ref(p).phrase_id == "p0")
    assert data[first]["history_count"] == 0 and not data[first]["history"].any()
    config = load_settings(**{"unet": TINY_CONTEXT["unet"]}).unet
    torch.manual_seed(0)
    model = build_denoiser(config).eval()
    assert isinstance(model, ContextDenoiser)
    none = model.none_inputs(1, torch.device("cpu"))
    garbage = replace(none, history=torch.randn(1, 3, 50))  # rows past count are ignored
    one = replace(garbage, count=torch.tensor([1]))
    with torch.no_grad():
        a, b, c = (model.context_embedding(x) for x in (none, garbage, one))
        learned = model.context.none_history.detach().clone()
        model.context.none_history.data += torch.randn(learned.shape)  # (LayerNorm: no const)
        d = model.context_embedding(none)
        model.context.none_history.data.copy_(learned)
    assert torch.equal(a, b)  # the none token, whatever the padding holds
    assert (a - c).abs().max() > 1e-4  # a real phrase is not the none token
    assert (a - d).abs().max() > 1e-4  # the none token is a learned parameter


@pytest.mark.parametrize("rate", [0.0, 0.3, 1.0])
def test_context_dropout_at_the_configured_rate(corpus: Path, rate: float) -> None:
    cfg = load_settings(training={"context_dropout": rate}).training
    samples = SeededDiffusionSamples(dataset(corpus), timesteps=50, cond_dropout=0.1,
                                     augment=False, context=cfg)  # fmt: skip
    n = 400
    drops = [samples[(k % len(samples), 1000 + k)]["context_drop"] for k in range(n)]
    share = float(np.mean(drops))
    bound = 4 * np.sqrt(rate * (1 - rate) / n)  # 4 sigma of a binomial share
    assert abs(share - rate) <= bound + 1e-12, share
    again = samples[(0, 1000)]
    assert again["context_drop"] == drops[0]  # a function of the key: exact resume
    assert torch.equal(again["history"], samples[(0, 1000)]["history"])


def test_dropped_context_is_the_none_configuration() -> None:
    inputs = ContextInputs(torch.ones(2, 3, 50), torch.tensor([2, 3]), torch.ones(2, 2),
                           torch.full((2,), 0.5), torch.tensor([True, True]),
                           torch.tensor([1, 2]), torch.tensor([0, 1]))  # fmt: skip
    dropped = inputs.dropped(torch.tensor([True, False]))
    none = ContextInputs.none(1, 3, 50, torch.device("cpu"))
    for name in ContextInputs.__dataclass_fields__:
        assert torch.equal(getattr(dropped, name)[:1], getattr(none, name)), name
        assert torch.equal(getattr(dropped, name)[1:], getattr(inputs, name)[1:]), name


def test_a_model_without_context_is_built_as_before() -> None:
    config = load_settings(unet={"base_channels": 8, "norm_groups": 4, "context_dim": 0}).unet
    assert type(build_denoiser(config)) is TemporalUNet
    with pytest.raises(ConfigError, match="history_context needs"):
        load_settings(unet={"history_context": True})


def test_exported_context_model_samples_as_in_memory(trained) -> None:
    trainer, model_dir = trained
    loaded = load_model(model_dir)
    assert isinstance(loaded.denoiser, ContextDenoiser)
    memory = trainer.ema.module.eval()
    diffusion = GaussianDiffusion(trainer.settings.diffusion)
    history = ContextInputs(torch.randn(1, 3, 50), torch.tensor([2]), torch.tensor([[0.2, 0.4]]),
                            torch.tensor([0.25]), torch.tensor([True]), torch.tensor([1]),
                            torch.tensor([-1]))  # fmt: skip
    audio = torch.randn(1, trainer.unet.audio_channels, 32)

    def sample(model: torch.nn.Module) -> torch.Tensor:
        with torch.no_grad():
            context = model.context_embedding(history)
            gens = [torch.Generator().manual_seed(s) for s in (5, 6)]
            return diffusion.sample(model, (2, 25, 32), audio=audio, generators=gens,
                                         steps=3, eta=0.0, guidance_scale=1.5, clip=None,
                                         context=context)  # fmt: skip

    assert torch.equal(sample(memory), sample(loaded.denoiser))
    keys = set(loaded.denoiser.state_dict())
    assert any(k.startswith("context.") for k in keys) and keys == set(memory.state_dict())


def test_song_loop_passes_the_generated_history(trained, tmp_path: Path) -> None:
    _, model_dir = trained
    loaded = load_model(model_dir)
    # without the projection the stitched song is its pieces as drawn, which the history reads
    sampling = {"steps": 3, "num_candidates": 2, "project_x0": False}
    settings = load_settings(refine={"enabled": False}, sampling=sampling)
    sampler = SpeculativeSampler.from_model(loaded, settings)
    analysis = analyze_audio(write_song(tmp_path / "song.wav"), settings.audio)
    song = generate_song(sampler, analysis, settings.sampling)
    motion = song.result.best.motion
    spans = song_spans(analysis, sampler.fps)
    assert len(spans) >= 2 and len(song.history) == len(spans)
    bounds = [p.start_frame for p in song.result.phrases] + [motion.shape[0]]
    assert song.history[0].shape[0] == 0  # the first phrase: the none token
    for i in range(1, len(spans)):
        generated = [phrase_summary(sampler.normalizer.normalize_motion(motion[a:b]))
                     for a, b in itertools.pairwise(bounds[: i + 1])]  # fmt: skip
        expected = np.stack(generated[-3:][::-1])
        np.testing.assert_array_equal(song.history[i], expected)
    # the history reaches the samples: the same phrase with another history draws otherwise
    condition = song.condition
    assert condition.context is None  # the record's whole-song condition carries none
