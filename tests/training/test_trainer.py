"""The training loop: schedule, accumulation, dropout, logging, divergence, widths, loading."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.checkpoint.training import Progress, latest_checkpoint, load_checkpoint
from cc_motiongen.config import Settings, load_settings, settings_to_dict
from cc_motiongen.device import capabilities
from cc_motiongen.errors import CheckpointError, ConfigError, DataError, TrainingDivergedError
from cc_motiongen.training.cloud import run_location
from cc_motiongen.training.data_order import STREAM_TRAIN, sample_seed
from cc_motiongen.training.run import check_data_widths, resumed_settings, smoke_settings, train
from cc_motiongen.training.schedule import amp_dtype, lr_factor
from cc_motiongen.training.train_data import prepare_train_data
from cc_motiongen.training.trainer import Trainer
from tiny_model import TINY, deep_merge

QUIET = {"val_every": 1000, "sample_every": 1000}  # cadences off where a test does not need them


def _settings(**sections: Any) -> Settings:
    return load_settings(**deep_merge(TINY, sections))


def _scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }


def test_lr_factor_warms_up_linearly_then_decays_by_cosine() -> None:
    assert [lr_factor(s, 4, 12) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    after = [lr_factor(s, 4, 12) for s in range(4, 13)]
    assert after[0] == 1.0 and after[-1] == pytest.approx(0.0, abs=1e-12)
    assert all(a > b for a, b in itertools.pairwise(after))
    assert lr_factor(8, 4, 12) == pytest.approx(0.5)  # half-way through the cosine
    assert lr_factor(0, 0, 10) == 1.0  # no warmup


def test_warmup_ends_at_the_configured_optimizer_step_with_accumulation(
    corpus: Path, tmp_path: Path
) -> None:
    peak, warmup, steps = 1e-3, 4, 8
    result = train(
        str(corpus),
        tmp_path,
        _settings(
            training={"grad_accum": 2, "warmup_steps": warmup},
            run={"max_steps": steps, **QUIET},
        ),
    )
    lrs = _scalars(tmp_path)["train/lr"]
    assert [s for s, _ in lrs] == list(range(1, steps + 1))  # one value per optimizer step
    for step, value in lrs:
        assert value == pytest.approx(peak * lr_factor(step - 1, warmup, steps), rel=1e-6)
    assert lrs[warmup - 1][1] == pytest.approx(peak) and lrs[warmup - 2][1] < peak
    # 16 batches of 2 = 32 samples: three epochs of the 9 training phrases, and 5 more
    progress = load_checkpoint(result.checkpoint).progress
    assert progress == Progress(epoch=3, step=steps, position=5, samples_seen=32)


def test_epochs_end_training_before_max_steps_with_a_shorter_last_window(
    corpus: Path, tmp_path: Path
) -> None:
    # 9 training phrases: two epochs are 18 samples, 9 batches of 2; windows of 4 batches
    result = train(
        str(corpus),
        tmp_path,
        _settings(training={"grad_accum": 4}, run={"epochs": 2, "max_steps": 100, **QUIET}),
    )
    assert (result.step, result.epoch) == (3, 2)
    progress = load_checkpoint(result.checkpoint).progress
    assert (progress.samples_seen, progress.position) == (18, 0)


def test_logged_dropout_fraction_is_the_fraction_of_zeroed_conditions(
    corpus: Path, tmp_path: Path
) -> None:
    settings = _settings(training={"cond_dropout": 0.5}, run={"max_steps": 10, **QUIET})
    data = prepare_train_data(str(corpus), settings)
    trainer = Trainer(settings, data, tmp_path)
    seen: list[float] = []

    def record(module: torch.nn.Module, args: tuple[Any, ...]) -> None:
        if module.training:  # training forwards only (validation runs in eval mode)
            audio = args[2]  # forward(x_t, t, audio, context)
            zeroed = (audio.flatten(1) == 0).all(dim=1)
            seen.append(float(zeroed.float().mean()))

    trainer.model.register_forward_pre_hook(record)
    trainer.fit()
    logged = [v for _, v in _scalars(tmp_path)["train/dropped_fraction"]]
    assert len(seen) == 10 and 0.0 < sum(seen) / len(seen) < 1.0
    assert logged == pytest.approx(seen, abs=1e-6)


def test_dropout_draws_hit_the_configured_rate(corpus: Path) -> None:
    data = prepare_train_data(str(corpus), _settings(training={"cond_dropout": 0.3}))
    draws = [
        data.train[(i, sample_seed(0, STREAM_TRAIN, epoch, i))]["drop"]
        for epoch in range(40)
        for i in range(len(data.train))
    ]
    fraction = sum(draws) / len(draws)  # 360 draws: 0.3 +- 0.1 is over 4 standard deviations
    assert abs(fraction - 0.3) < 0.1


def test_tensorboard_event_files_hold_every_scalar(corpus: Path, tmp_path: Path) -> None:
    weights = {
        "loss_velocity": 0.1,
        "loss_acceleration": 0.1,
        "loss_quat_norm": 0.1,
        "loss_phase_range": 0.1,
    }
    train(str(corpus), tmp_path, _settings(training=weights, run={"max_steps": 6, "val_every": 3}))
    scalars = _scalars(tmp_path)
    expected = {
        "train/loss",
        "train/lr",
        "train/grad_norm",
        "train/dropped_fraction",
        "train/samples_per_s",
        "val/loss",
        "val/loss_ema",
        "sample/abs_max",
        "train/loss_velocity",
        "train/loss_acceleration",
        "train/loss_quat_norm",
        "train/loss_phase_range",
    }
    assert expected <= set(scalars)
    assert [s for s, _ in scalars["val/loss"]] == [3, 6]
    assert all(math.isfinite(v) for series in scalars.values() for _, v in series)
    assert all(v > 0 for _, v in scalars["train/loss_velocity"])


def test_huge_learning_rate_raises_the_typed_error_and_keeps_the_last_checkpoint(
    corpus: Path, tmp_path: Path
) -> None:
    settings = _settings(
        training={"lr": 1e30, "warmup_steps": 0, "grad_clip": 1.0},
        run={"checkpoint_every": 1, **QUIET},
    )
    with pytest.raises(TrainingDivergedError) as info:
        train(str(corpus), tmp_path, settings)
    step = info.value.step
    assert step >= 2 and f"step {step}" in str(info.value)
    latest = latest_checkpoint(tmp_path)
    assert latest is not None and load_checkpoint(latest).progress.step == step - 1
    loaded = load_model(tmp_path)  # no RUN/model: the latest checkpoint's EMA weights
    assert loaded.step == step - 1
    assert all(torch.isfinite(p).all() for p in loaded.denoiser.parameters())


def test_model_widths_come_from_the_data_and_load_model_reads_the_export(
    corpus: Path, tmp_path: Path
) -> None:
    settings = _settings(unet={"audio_channels": 7}, run={"max_steps": 3, **QUIET})
    result = train(str(corpus), tmp_path, settings)
    loaded = load_model(tmp_path)  # RUN/model
    assert loaded.source == tmp_path / "model" and loaded.step == 3
    assert loaded.settings.unet.audio_channels == 163  # read from the data, not the config
    ema = load_checkpoint(result.checkpoint).ema
    for key, value in loaded.denoiser.state_dict().items():
        assert torch.equal(value, ema[key]), key
    gens = [torch.Generator().manual_seed(k) for k in range(2)]
    x = loaded.diffusion.sample(
        loaded.denoiser,
        (2, 25, 16),
        audio=torch.zeros(2, 163, 16),
        generators=gens,
        steps=3,
        eta=0.0,
        guidance_scale=1.0,
        clip=None,
    )
    assert x.shape == (2, 25, 16) and torch.isfinite(x).all()
    from_checkpoint = load_model(result.checkpoint)
    assert from_checkpoint.settings == loaded.settings


def test_the_model_takes_the_data_widths_and_the_settings_keep_the_users(
    corpus: Path, tmp_path: Path
) -> None:
    settings = _settings(unet={"audio_channels": 7}, run={"max_steps": 1, **QUIET})
    data = prepare_train_data(str(corpus), settings)
    trainer = Trainer(settings, data, tmp_path)
    assert trainer.settings is settings and settings.unet.audio_channels == 7  # not rewritten
    assert trainer.unet.audio_channels == data.audio_channels == 163
    assert trainer.model.in_channels == 25 + 163  # the U-Net was built for the data
    stored = trainer.stored_settings()
    assert stored["unet"]["audio_channels"] == 163 and stored["unet"]["base_channels"] == 8
    assert {k: v for k, v in stored.items() if k != "unet"} == {
        k: v for k, v in settings_to_dict(settings).items() if k != "unet"
    }


def test_a_resumed_run_refuses_data_of_another_audio_width(corpus: Path) -> None:
    data = prepare_train_data(str(corpus), _settings())
    stored = _settings(unet={"audio_channels": 7})  # as a checkpoint of a 7-channel model
    check_data_widths(stored, data, resumed=False)  # a fresh run takes the data's width
    with pytest.raises(DataError) as info:
        check_data_widths(stored, data, resumed=True)
    assert info.value.key == "unet.audio_channels" and "163" in str(info.value)


@pytest.mark.skipif(
    not capabilities("cpu").supports("bfloat16"), reason=capabilities("cpu").reasons["bfloat16"]
)
def test_bf16_autocast_trains_on_a_cpu_with_native_bfloat16(corpus: Path, tmp_path: Path) -> None:
    settings = _settings(training={"precision": "bfloat16"}, run={"max_steps": 3, **QUIET})
    result = train(str(corpus), tmp_path, settings)
    assert result.step == 3 and math.isfinite(result.loss)
    assert amp_dtype("bfloat16", "cpu") == torch.bfloat16


def test_smoke_defaults_give_way_to_explicit_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CCMG_RUN__MAX_STEPS", "120")
    config = tmp_path / "c.yaml"
    config.write_text("unet:\n  base_channels: 24\n")
    smoke = smoke_settings(load_settings(config, training={"batch_size": 5}))
    assert smoke.run.max_steps == 120  # environment
    assert smoke.unet.base_channels == 24  # file
    assert smoke.training.batch_size == 5  # flag / keyword
    assert smoke.unet.time_embed_dim == 32 and smoke.data.target_frames == 32  # tiny defaults
    monkeypatch.delenv("CCMG_RUN__MAX_STEPS")
    assert smoke_settings(load_settings()).run.max_steps == 20


def test_smoke_settings_leave_unchosen_fields_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    smoke = smoke_settings(load_settings())
    assert smoke.cloud.model_fields_set == set()  # a default prefix is not a user's choice
    assert run_location("gs://b-1/run1", smoke.cloud).prefix == "run1"
    monkeypatch.setenv("CCMG_CLOUD__GCS_PREFIX", "elsewhere")
    chosen = smoke_settings(load_settings())
    assert chosen.cloud.model_fields_set == {"gcs_prefix"}
    with pytest.raises(ConfigError, match="disagree"):  # an explicit prefix is still checked
        run_location("gs://b-1/run1", chosen.cloud)


def test_resume_keeps_the_stored_settings_but_takes_the_run_length(tmp_path: Path) -> None:
    stored = load_settings(training={"lr": 1e-3}, run={"max_steps": 10}, unet={"base_channels": 16})
    now = load_settings(training={"lr": 5.0}, run={"max_steps": 40, "checkpoint_every": 7})
    merged = resumed_settings(stored, now)
    assert merged.training.lr == 1e-3 and merged.unet.base_channels == 16
    assert merged.run.max_steps == 40 and merged.run.checkpoint_every == 7


def test_restoring_a_checkpoint_whose_parameters_differ_names_the_checkpoint(
    corpus: Path, tmp_path: Path
) -> None:
    settings = _settings(run={"max_steps": 2, **QUIET})
    result = train(str(corpus), tmp_path / "run", settings)
    ckpt = load_checkpoint(result.checkpoint)
    renamed = next(k for k in ckpt.model if k.endswith("out_conv.weight"))
    ckpt.model["old_" + renamed] = ckpt.model.pop(renamed)  # as a checkpoint of another version
    data = prepare_train_data(str(corpus), settings)
    trainer = Trainer(settings, data, tmp_path / "again")
    with pytest.raises(CheckpointError, match="does not fit this model") as info:
        trainer.restore(ckpt, result.checkpoint)
    assert str(result.checkpoint) in str(info.value) and "out_conv.weight" in str(info.value)


def test_training_in_a_precision_the_cpu_lacks_is_refused_before_any_step(
    corpus: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cc_motiongen import device

    avx2 = device._cpu_capabilities(frozenset({"avx", "avx2", "fma"}), "AVX2-only CPU")
    monkeypatch.setattr(device, "capabilities", lambda kind: avx2)
    settings = _settings(training={"precision": "bfloat16"}, run={"max_steps": 3, **QUIET})
    with pytest.raises(ConfigError) as err:
        train(str(corpus), tmp_path / "run", settings)
    assert err.value.key == "training.precision" and "avx512_bf16" in str(err.value)
    assert not (tmp_path / "run" / "checkpoints").exists()
    auto = _settings(training={"precision": "auto"}, run={"max_steps": 2, **QUIET})
    assert train(str(corpus), tmp_path / "auto", auto).step == 2  # auto: float32 there
