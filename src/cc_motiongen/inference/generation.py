"""Generating: model and condition in, a generation in memory out.

:func:`generate` resolves the model (:func:`resolve_model`, the one place the bundled model
plugs in), builds the sampler, generates one stored phrase (``data.condition.stored_phrase``)
with :meth:`SpeculativeSampler.generate` or a whole audio file phrase by phrase with
``generate_song``, and decodes the returned motion once. With an :class:`EditRequest`
(``--edit PREVIOUS --from S --to E``) a stretch of an earlier song is regenerated
(``inference.edit``); the record notes it under ``"edit"``. Writing the folder and its report
is the command layer's (``commands.generation``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from cc_motiongen.config import SamplingConfig, Settings
from cc_motiongen.errors import CheckpointError, ConfigError
from cc_motiongen.output.folder import load_generation
from cc_motiongen.output.record import EditRecord, GenerationInfo, InputRecord, ModelRecord
from cc_motiongen.paths import check_input_file
from cc_motiongen.results import GenerationResult
from cc_motiongen.types import AudioCondition

if TYPE_CHECKING:  # torch-heavy: imported when generating, so a usage error answers at once
    from cc_motiongen.checkpoint.exported import LoadedModel
    from cc_motiongen.inference.edit import EditRequest
    from cc_motiongen.inference.sampler import SpeculativeSampler
    from cc_motiongen.render.decode import DecodedMotion

BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "assets" / "model"
MIN_FRAMES = 16  # the shortest phrase generated (as inference.sampler.MIN_FRAMES)


def resolve_model(path: str | Path | None) -> Path:
    """The model folder to load: an exported ``RUN/model/``, a checkpoint or a run folder.

    ``None`` means the bundled model shipped inside the package (``cc_motiongen/assets/model``);
    when that is absent (a source tree without it) the error says what to pass.
    """
    if path is None and BUNDLED_MODEL.is_dir():
        return BUNDLED_MODEL
    if path is None:
        raise ConfigError(
            "no model given and no bundled model is installed yet: pass --model with an "
            "exported model folder (RUN/model/) or a run folder (train one with "
            "`cc-motiongen train`)",
            key="--model",
        )
    folder = Path(path)
    if not folder.is_dir():
        raise CheckpointError("model folder not found", file=folder, expected="a directory")
    return folder


def load_generation_model(model: str | Path | None, device: str) -> LoadedModel:
    """The model ``generate`` samples with (:func:`resolve_model`), loaded on ``device``
    (``auto`` resolved as ``device.resolve_device`` does)."""
    folder = resolve_model(model)  # before the heavy imports: a usage error answers at once
    from cc_motiongen.checkpoint.exported import load_model
    from cc_motiongen.device import resolve_device

    return load_model(folder, device=resolve_device(device))


def frames_for(duration_s: float, fps: float) -> int:
    """Motion frames of a phrase: its duration at the motion frame rate (at least 16)."""
    return max(round(duration_s * fps), MIN_FRAMES)


def sampling_with(
    base: SamplingConfig,
    *,
    num_candidates: int | None = None,
    steps: int | None = None,
    guidance_scale: float | None = None,
    eta: float | None = None,
    seed: int | None = None,
    min_passing: int | None = None,
    max_candidates: int | None = None,
    return_all: bool | None = None,
) -> SamplingConfig:
    """``base`` with the given (non-None) fields replaced, validated like the config file."""
    given = dict(
        num_candidates=num_candidates,
        steps=steps,
        guidance_scale=guidance_scale,
        eta=eta,
        seed=seed,
        min_passing=min_passing,
        max_candidates=max_candidates,
        return_all=return_all,
    )
    update = {k: v for k, v in given.items() if v is not None}
    try:
        return SamplingConfig(**{**base.model_dump(), **update})
    except ValidationError as exc:
        key = ".".join(str(p) for p in exc.errors()[0]["loc"])
        raise ConfigError(f"invalid sampling option: {exc.errors()[0]['msg']}", key=key) from exc


def with_refine(settings: Settings, enabled: bool | None) -> Settings:
    """``settings`` with ``refine.enabled`` replaced (``--refine/--no-refine``; None: as is)."""
    if enabled is None:
        return settings
    refine = settings.refine.model_copy(update={"enabled": enabled})
    return settings.model_copy(update={"refine": refine})


@dataclass(frozen=True)
class GenerateOptions:
    """The options of one generation, as ``generate``'s flags give them: the model (None: the
    bundled one), whether every candidate's motion is kept, ``refine.enabled`` and the sampling
    fields (None: the settings' value)."""

    model: str | Path | None = None
    store_all: bool = False
    refine: bool | None = None
    num_candidates: int | None = None
    steps: int | None = None
    guidance_scale: float | None = None
    eta: float | None = None
    seed: int | None = None
    min_passing: int | None = None
    max_candidates: int | None = None

    def sampling(self, base: SamplingConfig) -> SamplingConfig:
        """``base`` with these sampling fields, every candidate returned (the record lists
        every candidate; ``store_all`` decides which motions are kept)."""
        return sampling_with(
            base,
            num_candidates=self.num_candidates,
            steps=self.steps,
            guidance_scale=self.guidance_scale,
            eta=self.eta,
            seed=self.seed,
            min_passing=self.min_passing,
            max_candidates=self.max_candidates,
            return_all=True,
        )


@dataclass(frozen=True)
class Generation:
    """One generation in memory, before it is written: the result, the condition it was drawn
    for, result.json's caller facts (``info``: input, model, sampling and the recorded
    sections, an ``edit`` record for an edit) and the returned motion decoded once."""

    result: GenerationResult
    condition: AudioCondition
    info: GenerationInfo
    decoded: DecodedMotion


def check_request(
    out: str | Path,
    *,
    features: str | Path | None,
    audio: str | Path | None,
    edit: EditRequest | None,
) -> None:
    """Exactly one of ``features`` and ``audio``; an edit's song, earlier folder and ``out``
    checked before any work."""
    if (features is None) == (audio is None):
        raise ConfigError("give exactly one of --features PHRASE.audio.npz or --audio FILE")
    if edit is not None:
        _check_edit(edit, out, audio)


def generate(
    settings: Settings,
    options: GenerateOptions,
    *,
    features: str | Path | None = None,
    audio: str | Path | None = None,
    edit: EditRequest | None = None,
    loaded: LoadedModel | None = None,
    audio_as: str | Path | None = None,
    source: str = "",
) -> Generation:
    """Load the model (unless ``loaded``: a catalogue's song process loads it once), generate
    one stored phrase (``features``), a whole audio file (``audio``) or a stretch of an earlier
    song (``edit``), and decode the returned motion once (``render.decode``, as ``export
    --bvh`` decodes ``best.npy``; ``source`` names it in errors): the body's Beat Alignment
    Score in the result (``inference.on_beat``), and the decoding the report's player and the
    dance files use. ``audio_as``: the song's path as result.json records it."""
    sampling = options.sampling(settings.sampling)
    if loaded is None:
        loaded = load_generation_model(options.model, settings.device)
    from cc_motiongen.inference.sampler import SpeculativeSampler

    settings = with_refine(settings, options.refine)
    sampler = SpeculativeSampler.from_model(loaded, settings)
    edited: EditRecord | None = None
    if features is not None:
        result, condition = _generate_phrase(sampler, features, settings, sampling)
    elif edit is not None:
        assert audio is not None  # checked by check_request
        result, condition, edited = _generate_edit(sampler, audio, settings, sampling, edit)
    else:
        assert audio is not None  # exactly one of the two, checked by check_request
        result, condition = _generate_song(sampler, audio, settings, sampling)
    info = GenerationInfo(
        input=input_record(features, audio, audio_as),
        model=ModelRecord(str(loaded.source or options.model), loaded.step),
        # the timesteps: the model's spacing unless the settings set one (from_model)
        sampling={
            **sampling.model_dump(),
            "timestep_spacing": sampler.diffusion.config.timestep_spacing,
        },
        refine=settings.refine.model_dump(),
        sanity=settings.sanity.model_dump(),
        musicality=settings.musicality.model_dump(),
        edit=edited,
    )
    from cc_motiongen.inference.on_beat import with_body_beats
    from cc_motiongen.render.decode import decode_motion

    best = result.best.motion.astype("float32")  # as best.npy holds it (export decodes that)
    decoded = decode_motion(best, sampler.fps, source=source)
    result = with_body_beats(result, decoded, condition)
    return Generation(result, condition, info, decoded)


def input_record(
    features: str | Path | None, audio: str | Path | None, audio_as: str | Path | None = None
) -> InputRecord:
    """result.json's ``input``: the file generated from (recorded as ``audio_as`` when given)
    and its SHA-256 (an edit checks that it regenerates the same song)."""
    return InputRecord(
        features=_text(features),
        audio=_text(audio_as or audio),
        audio_sha256=None if audio is None else file_sha256(Path(audio)),
    )


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file, read in blocks (a song may be long)."""
    import hashlib

    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _generate_phrase(
    sampler: SpeculativeSampler, features: str | Path, settings: Settings, sampling: SamplingConfig
) -> tuple[GenerationResult, AudioCondition]:
    """One stored phrase: its condition and its generation."""
    from cc_motiongen.data.condition import stored_phrase

    phrase = stored_phrase(features, settings)
    condition = phrase.to_condition()
    frames = frames_for(phrase.duration, sampler.fps)
    return sampler.generate(condition, frames, sampling), condition


def _generate_song(
    sampler: SpeculativeSampler, audio: str | Path, settings: Settings, sampling: SamplingConfig
) -> tuple[GenerationResult, AudioCondition]:
    """A whole audio file, analysed once and generated phrase by phrase."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.inference.song import generate_song
    from cc_motiongen.results import with_beat_confidence

    analysis = analyze_audio(audio, settings.audio)
    song = generate_song(sampler, analysis, sampling, progress=True)
    level = settings.audio.min_beat_confidence
    return with_beat_confidence(song.result, analysis.beat_confidence, level), song.condition


def edit_request(
    source: Path | None,
    start: float | None,
    end: float | None,
    keep_channels: str | None,
    path: Path | None,
) -> EditRequest | None:
    """The ``--edit`` options as an EditRequest (None without ``--edit``), checked together."""
    if source is None:
        if (start, end, keep_channels, path) != (None, None, None, None):
            raise ConfigError("--from, --to, --keep-channels and --path need --edit", key="--edit")
        return None
    if start is None or end is None:
        raise ConfigError("--edit needs --from and --to (seconds)", key="--from/--to")
    from cc_motiongen.inference.edit import EditRequest

    names = tuple(n.strip() for n in (keep_channels or "").split(",") if n.strip())
    return EditRequest(Path(source), float(start), float(end), names, path)


def _check_edit(edit: EditRequest, out: str | Path, audio: str | Path | None) -> None:
    if audio is None:
        raise ConfigError("--edit regenerates a stretch of a song: give its --audio", key="--edit")
    if Path(out).resolve() == edit.source.resolve():
        raise ConfigError(
            "--out must differ from --edit (the earlier result is never changed)",
            key="--out",
            found=str(out),
        )
    from cc_motiongen.inference.edit import check_previous_song

    song = input_record(None, check_input_file(Path(audio), "audio file"))
    check_previous_song(load_generation(edit.source), edit.source, song)  # before any work


def _generate_edit(
    sampler: SpeculativeSampler,
    audio: str | Path,
    settings: Settings,
    sampling: SamplingConfig,
    edit: EditRequest,
) -> tuple[GenerationResult, AudioCondition, EditRecord]:
    """The song analysed again, the earlier result read, the stretch regenerated."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.inference.edit import check_previous_grid, edit_song

    previous = load_generation(edit.source)  # refused unless it matches its manifest
    analysis = analyze_audio(audio, settings.audio)
    check_previous_grid(previous, edit.source, sampler.fps, analysis)
    done = edit_song(sampler, analysis, sampling, previous.best, edit)
    return done.result, done.condition, done.record


def _text(path: str | Path | None) -> str | None:
    return None if path is None else str(path)
