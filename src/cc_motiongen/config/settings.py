"""The settings root and how it is read: typed, validated once at the edge.

:class:`Settings` reads, in increasing priority: defaults, a YAML/JSON file (``CCMG_CONFIG_FILE``
or ``--config``), environment variables (``CCMG_`` prefix, ``__`` between levels, e.g.
``CCMG_TRAINING__LR=3e-4``) and keyword arguments. Every error is a :class:`ConfigError` naming
the key; typos list the keys allowed there, and keys that moved name their new place. Stored
settings (checkpoints) are read from their dict alone and migrated from older layouts.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import yaml
from pydantic import BaseModel, ValidationError, model_validator
from pydantic.fields import FieldInfo
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from cc_motiongen.config.sections import (
    AudioConfig,
    CloudConfig,
    DataConfig,
    Device,
    DiffusionConfig,
    DistributedConfig,
    MotionConfig,
    MusicalityConfig,
    RefineConfig,
    RunConfig,
    SamplingConfig,
    SanityConfig,
    TrainingConfig,
    UNetConfig,
)
from cc_motiongen.errors import ConfigError
from cc_motiongen.paths import check_input_file

ENV_PREFIX = "CCMG_"
ENV_DELIMITER = "__"
CONFIG_FILE_ENV = "CCMG_CONFIG_FILE"
# CCMG_* variables that are not settings: the config file and the container entrypoint's inputs.
NON_SETTINGS_ENV = frozenset({"CONFIG_FILE", "DATA_URL", "RUN_DIR"})
# Keys that moved, old -> new. A user's file or environment with an old key is an error naming the
# new one; a stored configuration (a checkpoint written before the move) is migrated.
MOVED_KEYS: dict[str, str] = {
    "training.amp": "training.precision",
    **{f"training.{k}": f"run.{k}" for k in RunConfig.model_fields},
    "training.gcs_bucket": "cloud.gcs_bucket",
    "training.gcs_prefix": "cloud.gcs_prefix",
    "training.dist_timeout_s": "distributed.timeout_s",
    "sampling.refine": "refine.enabled",
    **{f"sampling.refine_{k}": f"refine.{k}" for k in RefineConfig.model_fields if k != "enabled"},
}
# Keys that were removed, key -> why. A user's file or environment with one is an error saying
# why; a stored configuration drops it.
_NO_STEP_SCALE = "refinement takes full quasi-Newton steps (SciPy's L-BFGS-B); remove the key"
REMOVED_KEYS: dict[str, str] = {"refine.lr": _NO_STEP_SCALE, "sampling.refine_lr": _NO_STEP_SCALE}
# training.amp's values in the precision vocabulary.
AMP_PRECISION = {"none": "float32", "bf16": "bfloat16", "fp16": "float16"}


class FileSource(PydanticBaseSettingsSource):
    """Reads a YAML or JSON settings file; its keys go through the same strict validation."""

    def __init__(self, settings_cls: type[BaseSettings], path: Path | None) -> None:
        super().__init__(settings_cls)
        self.path = path

    def get_field_value(self, field: FieldInfo, field_name: str) -> tuple[Any, str, bool]:
        raise NotImplementedError  # __call__ returns the whole document at once

    def __call__(self) -> dict[str, Any]:
        return {} if self.path is None else read_config_file(self.path)


def read_config_file(path: Path) -> dict[str, Any]:
    """Parse a YAML or JSON config file into a dict, with errors naming the file."""
    check_input_file(path, "config file", ConfigError, "a YAML or JSON settings file")
    text = path.read_text(encoding="utf-8")
    try:
        doc = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"config file is not valid YAML/JSON: {exc}", file=path) from exc
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError(
            "config file must hold a mapping", file=path, expected="mapping", found=type(doc)
        )
    return doc


class Settings(BaseSettings):
    """All settings of cc_motiongen, one frozen section per subsystem."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX,
        env_nested_delimiter=ENV_DELIMITER,
        extra="forbid",
        frozen=True,
    )

    device: Device = "auto"
    motion: MotionConfig = MotionConfig()
    audio: AudioConfig = AudioConfig()
    diffusion: DiffusionConfig = DiffusionConfig()
    unet: UNetConfig = UNetConfig()
    sanity: SanityConfig = SanityConfig()
    musicality: MusicalityConfig = MusicalityConfig()
    training: TrainingConfig = TrainingConfig()
    run: RunConfig = RunConfig()
    cloud: CloudConfig = CloudConfig()
    distributed: DistributedConfig = DistributedConfig()
    sampling: SamplingConfig = SamplingConfig()
    refine: RefineConfig = RefineConfig()
    data: DataConfig = DataConfig()
    config_file: ClassVar[Path | None] = None  # set on the per-call subclass of load_settings
    stored_only: ClassVar[bool] = False

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        if cls.stored_only:  # checkpoints: the stored dict alone
            return (init_settings,)
        return init_settings, env_settings, FileSource(settings_cls, cls.config_file)

    @model_validator(mode="before")
    @classmethod
    def _refuse_moved_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for old, new, values, key in moved_keys_in(data):
                raise moved_key_error(old, new, values[key])
            for old, why, values, key in moved_keys_in(data, REMOVED_KEYS):
                raise ConfigError(
                    f"{old} was removed: {why}", key=old, found=f"{old}: {values[key]!r}"
                )
        return data

    @model_validator(mode="after")
    def _check_cross_fields(self) -> Settings:
        if self.unet.motion_channels != self.motion.channels:
            raise ValueError(
                f"unet.motion_channels ({self.unet.motion_channels}) must equal "
                f"motion.channels ({self.motion.channels})"
            )
        clip = self.diffusion.clip_value
        if clip is not None and clip > self.sanity.max_abs:
            raise ValueError(
                f"diffusion.clip_value ({clip}) exceeds sanity.max_abs ({self.sanity.max_abs}); "
                "the sampler's clamp must lie inside the sanity bound"
            )
        return self


def moved_keys_in(
    doc: dict[str, Any], table: dict[str, str] = MOVED_KEYS
) -> list[tuple[str, str, dict[str, Any], str]]:
    """``(old, new, section dict, key)`` of every key of ``table`` (old -> new, by default the
    moved keys) present in a settings dict."""
    found = []
    for old, new in table.items():
        section, key = old.split(".")
        values = doc.get(section)
        if isinstance(values, dict) and key in values:
            found.append((old, new, values, key))
    return found


def moved_key_error(old: str, new: str, value: Any) -> ConfigError:
    """The error for a key that moved: where it lives now, and the value to write there."""
    if old == "training.amp":
        mapped = AMP_PRECISION.get(str(value), "one of float32, bfloat16, float16, auto")
        hint = f"none -> float32, bf16 -> bfloat16, fp16 -> float16: set {new}: {mapped}"
    else:
        hint = f"set {new}: {value!r}"
    return ConfigError(
        f"{old} has moved to {new} ({hint})", key=old, expected=new, found=f"{old}: {value!r}"
    )


def migrate_stored(doc: dict[str, Any]) -> dict[str, Any]:
    """A stored settings dict in today's layout: keys of older layouts moved to their sections,
    removed keys dropped."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in doc.items()}
    if isinstance(out.get("data"), dict):  # stored before phrases had a floor frame: world
        out["data"].setdefault("phrase_frame", "world")
    for _, _, values, key in moved_keys_in(out, REMOVED_KEYS):
        values.pop(key)
    for old, new, values, key in moved_keys_in(out):
        value = values.pop(key)
        if old == "training.amp":
            value = AMP_PRECISION.get(value, value)
        new_section, new_key = new.split(".")
        out.setdefault(new_section, {})[new_key] = value
    return out


def _section_keys(path: tuple[str, ...]) -> list[str]:
    """Allowed keys at a dotted location of the settings tree."""
    model: type[BaseModel] = Settings
    for part in path:
        annotation = model.model_fields[part].annotation
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return sorted(model.model_fields)


def _explain(exc: ValidationError, source: str) -> ConfigError:
    lines = []
    first_key = None
    for err in exc.errors():
        loc = tuple(str(p) for p in err["loc"])
        key = ".".join(loc)
        first_key = first_key or key
        if err["type"] == "extra_forbidden":
            allowed = ", ".join(_section_keys(loc[:-1]))
            lines.append(f"unknown key '{key}' (allowed here: {allowed})")
        else:
            lines.append(f"{key or 'settings'}: {err['msg']} (got {err.get('input')!r})")
    first = exc.errors()[0]
    expected = "a known key" if first["type"] == "extra_forbidden" else first["msg"]
    return ConfigError(
        f"invalid configuration from {source}: " + "; ".join(lines),
        key=first_key,
        expected=expected,
        found=repr(first.get("input")),
    )


def _check_env_typos() -> None:
    """pydantic-settings ignores unknown top-level CCMG_* variables; we refuse them."""
    known = {name.upper() for name in Settings.model_fields} | NON_SETTINGS_ENV
    for name in os.environ:
        if not name.upper().startswith(ENV_PREFIX):
            continue
        head = name[len(ENV_PREFIX) :].split(ENV_DELIMITER)[0].upper()
        if head not in known:
            allowed = ", ".join(sorted(Settings.model_fields))
            raise ConfigError(
                f"unknown environment variable {name} (sections: {allowed})", key=name
            )


Override = str | Mapping[str, object]  # a section's fields by name (``device``: its value)


def load_settings(config_file: str | Path | None = None, **overrides: Override) -> Settings:
    """Build the settings from defaults, a file, the environment and keyword overrides (one per
    section, e.g. ``run={"max_steps": 5}``, validated as the file's keys are).

    ``config_file`` wins over ``CCMG_CONFIG_FILE``. Every error is a :class:`ConfigError`
    naming the bad key and, for typos, the allowed keys. Re-entrant: the file is a property of
    a per-call subclass, not of the module.
    """
    path = config_file or os.environ.get(CONFIG_FILE_ENV)
    _check_env_typos()
    source = f"file {path}, environment and arguments" if path else "environment and arguments"
    reader = type("FileSettings", (Settings,), {"config_file": Path(path) if path else None})
    try:
        return _plain(reader(**overrides))
    except ValidationError as exc:
        raise _explain(exc, source) from exc


def _plain(built: Settings) -> Settings:
    """The validated values as a plain :class:`Settings` (not the reading subclass), keeping
    which fields were set explicitly."""
    return Settings.model_construct(_fields_set=built.model_fields_set, **dict(built))


def settings_to_dict(settings: Settings) -> dict[str, Any]:
    """Plain JSON-safe dict (tuples as lists) of the resolved settings."""
    return json.loads(settings.model_dump_json())


def settings_from_dict(doc: dict[str, Any]) -> Settings:
    """Rebuild settings from a stored dict (checkpoints), ignoring environment and files."""
    try:
        return _plain(_StoredSettings(**migrate_stored(doc)))
    except ValidationError as exc:
        raise _explain(exc, "stored configuration") from exc


class _StoredSettings(Settings):
    """Settings built from a dict only: no environment, no file (used for checkpoints)."""

    stored_only: ClassVar[bool] = True
