"""Configuration: validators, sources (env, file, code), typos at depth, keys that moved."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from cc_motiongen.config import (
    MOVED_KEYS,
    AudioConfig,
    Settings,
    UNetConfig,
    load_settings,
    settings_from_dict,
    settings_to_dict,
)
from cc_motiongen.errors import ConfigError


def test_defaults_resolve_and_round_trip() -> None:
    settings = load_settings()
    assert settings.motion.channels == 25
    assert settings.audio.feature_dim == 163
    assert settings_to_dict(settings_from_dict(settings_to_dict(settings))) == settings_to_dict(
        settings
    )


def test_sections_are_frozen() -> None:
    settings = load_settings()
    with pytest.raises(ValueError, match="frozen"):
        settings.diffusion.timesteps = 3  # type: ignore[misc]


# ---------------------------------------------------------------- validators: pass and fail


def test_unet_channels_must_equal_motion_channels() -> None:
    assert load_settings(unet={"motion_channels": 25}).unet.motion_channels == 25
    with pytest.raises(ConfigError, match=r"unet.motion_channels \(24\) must equal"):
        load_settings(unet={"motion_channels": 24})


def test_attention_heads_must_divide_width_at_every_level() -> None:
    assert UNetConfig(base_channels=64, attention_levels=(1, 2), attention_heads=8)
    with pytest.raises(ValueError, match="does not divide the width 192 at attention level 2"):
        UNetConfig(
            base_channels=48,
            channel_mults=(1, 2, 4),
            attention_levels=(2,),
            attention_heads=5,
            norm_groups=8,
        )


def test_attention_level_must_exist() -> None:
    with pytest.raises(ValueError, match="levels are 0..2"):
        UNetConfig(attention_levels=(3,))


def test_audio_width_matches_bands_and_scalars() -> None:
    assert AudioConfig(include_zcr=True, feature_dim=164).feature_dim == 164
    assert AudioConfig().scalar_series == 3
    with pytest.raises(ValueError, match="feature_dim is 163 but"):
        AudioConfig(include_zcr=True)


@pytest.mark.parametrize(
    ("section", "key"),
    [
        ("sanity", "max_abs"),
        ("sanity", "jerk_max"),
        ("musicality", "beat_tolerance"),
        ("training", "lr"),
        ("motion", "fps"),
    ],
)
def test_thresholds_must_be_positive(section: str, key: str) -> None:
    assert getattr(getattr(load_settings(**{section: {key: 1.0}}), section), key) == 1.0
    with pytest.raises(ConfigError, match=f"{section}.{key}"):
        load_settings(**{section: {key: -1.0}})


def test_clamp_range_must_lie_inside_sanity_bound() -> None:
    ok = load_settings(diffusion={"clip_value": 10.0}, sanity={"max_abs": 20.0})
    assert ok.diffusion.clip_value == 10.0
    with pytest.raises(ConfigError, match="exceeds sanity.max_abs"):
        load_settings(diffusion={"clip_value": 30.0}, sanity={"max_abs": 20.0})


def test_choices_are_literal() -> None:
    with pytest.raises(ConfigError, match="diffusion.schedule"):
        load_settings(diffusion={"schedule": "sigmoid"})


# ---------------------------------------------------------------- sources


def test_env_override_at_depth_two(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CCMG_TRAINING__LR", "3e-4")
    monkeypatch.setenv("CCMG_DIFFUSION__TIMESTEPS", "500")
    settings = load_settings()
    assert settings.training.lr == pytest.approx(3e-4)
    assert settings.diffusion.timesteps == 500


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_file_override_at_depth_two(tmp_path: Path, suffix: str) -> None:
    doc = {"sampling": {"steps": 12}, "unet": {"base_channels": 32}}
    path = tmp_path / f"cfg{suffix}"
    path.write_text(json.dumps(doc) if suffix == ".json" else yaml.safe_dump(doc))
    settings = load_settings(path)
    assert settings.sampling.steps == 12
    assert settings.unet.base_channels == 32
    assert settings.sampling.guidance_scale == Settings().sampling.guidance_scale


def test_env_file_variable_and_priority(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({"sampling": {"steps": 12, "eta": 0.5}}))
    monkeypatch.setenv("CCMG_CONFIG_FILE", str(path))
    monkeypatch.setenv("CCMG_SAMPLING__STEPS", "7")
    settings = load_settings(sampling={"eta": 0.25})
    assert settings.sampling.steps == 7  # env beats file
    assert settings.sampling.eta == 0.25  # code beats file


def test_nested_typo_from_env_names_key_and_allowed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CCMG_DIFFUSION__TIMESTEP", "5")
    with pytest.raises(ConfigError, match=r"diffusion\.timestep.*allowed here:.*timesteps"):
        load_settings()


def test_top_level_typo_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CCMG_SAMPLNG__STEPS", "5")
    with pytest.raises(ConfigError, match="CCMG_SAMPLNG__STEPS"):
        load_settings()


def test_nested_typo_from_file(tmp_path: Path) -> None:
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({"sanity": {"jerk_mx": 3.0}}))
    with pytest.raises(ConfigError, match=r"sanity\.jerk_mx.*jerk_max"):
        load_settings(path)


def test_nested_typo_from_code() -> None:
    with pytest.raises(ConfigError, match=r"training\.learning_rate.*allowed here:.*\blr\b"):
        load_settings(training={"learning_rate": 1.0})


def test_bad_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "cfg.yaml"
    path.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="cfg.yaml"):
        load_settings(path)
    with pytest.raises(ConfigError, match="not found"):
        load_settings(tmp_path / "missing.yaml")


def test_stored_settings_ignore_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    doc = settings_to_dict(load_settings())
    monkeypatch.setenv("CCMG_SAMPLING__STEPS", "3")
    assert settings_from_dict(doc).sampling.steps == doc["sampling"]["steps"] != 3
    assert isinstance(settings_from_dict(doc), Settings)


@pytest.mark.parametrize(
    ("section", "old", "new"),
    [
        ("training", {"amp": "bf16"}, "training.precision: bfloat16"),
        ("training", {"max_steps": 10}, "run.max_steps"),
        ("training", {"gcs_bucket": "b"}, "cloud.gcs_bucket"),
        ("training", {"dist_timeout_s": 9.0}, "distributed.timeout_s"),
        ("sampling", {"refine": False}, "refine.enabled"),
        ("sampling", {"refine_steps": 3}, "refine.steps"),
    ],
)
def test_a_moved_key_names_its_new_place(section: str, old: dict, new: str) -> None:
    with pytest.raises(ConfigError, match="has moved to") as err:
        load_settings(**{section: old})
    assert new in str(err.value)
    assert err.value.key == f"{section}.{next(iter(old))}"


def test_a_moved_key_from_the_environment_or_a_file_names_its_new_place(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CCMG_TRAINING__AMP", "fp16")
    with pytest.raises(ConfigError, match=r"training\.precision: float16"):
        load_settings()
    monkeypatch.delenv("CCMG_TRAINING__AMP")
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump({"training": {"keep_last": 4}}))
    with pytest.raises(ConfigError, match=r"run\.keep_last"):
        load_settings(path)


def test_every_moved_key_exists_in_its_new_section() -> None:
    for new in MOVED_KEYS.values():
        section, key = new.split(".")
        assert key in Settings.model_fields[section].annotation.model_fields, new


def test_stored_settings_of_the_old_layout_migrate() -> None:
    doc = settings_to_dict(load_settings())
    for name in ("run", "cloud", "distributed", "refine"):
        doc.pop(name)
    doc["training"].update(amp="bf16", max_steps=77, gcs_prefix="p", dist_timeout_s=12.0)
    doc["sampling"].update(refine=False, refine_steps=9, refine_score_margin=0.5)
    stored = settings_from_dict(doc)
    assert stored.training.precision == "bfloat16"
    assert stored.run.max_steps == 77 and stored.cloud.gcs_prefix == "p"
    assert stored.distributed.timeout_s == 12.0
    assert not stored.refine.enabled and stored.refine.steps == 9
    assert stored.refine.score_margin == 0.5


def test_a_removed_key_says_why_and_a_stored_one_is_dropped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(ConfigError, match=r"refine\.lr was removed: .*L-BFGS-B") as err:
        load_settings(refine={"lr": 0.5})
    assert err.value.key == "refine.lr"
    monkeypatch.setenv("CCMG_REFINE__LR", "1.0")
    with pytest.raises(ConfigError, match=r"refine\.lr was removed"):
        load_settings()
    monkeypatch.delenv("CCMG_REFINE__LR")
    doc = settings_to_dict(load_settings(refine={"steps": 7}))
    doc["refine"]["lr"] = 1.0  # what every model exported before the removal stores
    doc["sampling"]["refine_lr"] = 1.0  # and the layout before that
    stored = settings_from_dict(doc)
    assert stored.refine.steps == 7 and "lr" not in settings_to_dict(stored)["refine"]


def test_loading_is_reentrant_the_file_belongs_to_the_call(tmp_path: Path) -> None:
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text(yaml.safe_dump({"sampling": {"steps": 3}}))
    second.write_text(yaml.safe_dump({"sampling": {"steps": 4}}))
    assert load_settings(first).sampling.steps == 3
    assert load_settings(second).sampling.steps == 4
    assert load_settings().sampling.steps == Settings().sampling.steps
    assert type(load_settings(first)) is Settings


# ---------------------------------------------------------------- strict values in every section


def _fields_of(kind: type) -> list[tuple[str, str]]:
    """(section, field) of every field whose type is ``kind`` (or ``kind | None``)."""
    from cc_motiongen.config import Settings
    from cc_motiongen.config.sections import Section

    found = []
    for section, info in Settings.model_fields.items():
        model = info.annotation
        if not (isinstance(model, type) and issubclass(model, Section)):
            continue
        for name, field in model.model_fields.items():
            if field.annotation is kind or field.annotation == kind | None:
                found.append((section, name))
    return found


FLOAT_FIELDS = _fields_of(float)
INT_FIELDS = _fields_of(int)


def test_the_strict_tables_cover_every_section() -> None:
    assert len(FLOAT_FIELDS) > 40 and len(INT_FIELDS) > 30
    assert ("sampling", "guidance_scale") in FLOAT_FIELDS and ("sampling", "steps") in INT_FIELDS


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")], ids=str)
def test_no_float_setting_takes_nan_or_infinity(value: float) -> None:
    for section, name in FLOAT_FIELDS:
        with pytest.raises(ConfigError, match="finite number") as info:
            load_settings(**{section: {name: value}})
        assert info.value.key == f"{section}.{name}"


def test_no_integer_setting_takes_a_boolean(tmp_path: Path) -> None:
    for section, name in INT_FIELDS:
        with pytest.raises(ConfigError, match="found the boolean True") as info:
            load_settings(**{section: {name: True}})
        assert info.value.key == f"{section}.{name}"
    path = tmp_path / "c.yaml"
    path.write_text("sampling:\n  steps: true\n")  # what a YAML file says
    with pytest.raises(ConfigError, match="sampling.steps"):
        load_settings(path)


def test_the_environment_is_as_strict(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CCMG_SAMPLING__GUIDANCE_SCALE", "inf")
    with pytest.raises(ConfigError, match="finite number"):
        load_settings()
    monkeypatch.setenv("CCMG_SAMPLING__GUIDANCE_SCALE", "nan")
    with pytest.raises(ConfigError, match="finite number"):
        load_settings()
    monkeypatch.setenv("CCMG_SAMPLING__GUIDANCE_SCALE", "3.5")
    assert load_settings().sampling.guidance_scale == 3.5
    assert load_settings(sampling={"num_candidates": 4}).sampling.num_candidates == 4
