"""``cc-motiongen generate``: model and condition in, a generation folder out.

:func:`generate_to_folder` is thin: it resolves the model (:func:`resolve_model`, the one place
the bundled model plugs in), builds the sampler, generates one stored phrase
(``data.condition.stored_phrase``) with :meth:`SpeculativeSampler.generate` or a whole audio
file phrase by phrase with ``generate_song``, writes the folder (``output.folder``) and renders
its report (``report.render``). :func:`summary_lines` is what the command prints. With
``edit`` (``--edit PREVIOUS --from S --to E``) a stretch of an earlier song is regenerated
(``inference.edit``); result.json records it under ``"edit"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from cc_motiongen.config import SamplingConfig, Settings
from cc_motiongen.errors import CheckpointError, ConfigError
from cc_motiongen.output.folder import (
    check_generation_target,
    load_generation,
    staged_generation,
    write_generation,
)
from cc_motiongen.paths import check_input_file
from cc_motiongen.report.render import render_report
from cc_motiongen.results import GenerationResult
from cc_motiongen.types import AudioCondition

if TYPE_CHECKING:  # torch-heavy: imported when generating, so a usage error answers at once
    from cc_motiongen.checkpoint.exported import LoadedModel
    from cc_motiongen.inference.edit import EditRequest
    from cc_motiongen.inference.sampler import SpeculativeSampler
    from cc_motiongen.render.decode import DecodedMotion

BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "assets" / "model"
MIN_FRAMES = 16  # the shortest phrase generated (as inference.sampler.MIN_FRAMES)
RECORDED_SECTIONS = ("refine", "sanity", "musicality")  # stored in result.json after sampling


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


def sampling_with(base: SamplingConfig, **overrides: Any) -> SamplingConfig:
    """``base`` with the given (non-None) fields replaced, validated like the config file."""
    update = {k: v for k, v in overrides.items() if v is not None}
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


def generate_to_folder(out: str | Path, settings: Settings, **options: Any) -> GenerationResult:
    """``cc-motiongen generate``: :func:`generate_and_decode` (its options) without the decoded
    motion it also returns."""
    return generate_and_decode(out, settings, **options)[0]


def generate_and_decode(
    out: str | Path,
    settings: Settings,
    *,
    model: str | Path | None,
    features: str | Path | None = None,
    audio: str | Path | None = None,
    store_all: bool = False,
    refine: bool | None = None,
    report: bool = True,
    edit: EditRequest | None = None,
    loaded: LoadedModel | None = None,
    staged: bool = True,
    audio_as: str | Path | None = None,
    bvh: Path | None = None,
    mp4: Path | None = None,
    **overrides: Any,
) -> tuple[GenerationResult, DecodedMotion]:
    """``cc-motiongen generate``: load the model, generate one stored phrase (``features``) or
    a whole audio file (``audio``), or a stretch of an earlier song (``edit``), write the
    generation folder and its report. ``overrides`` are SamplingConfig fields (None = config);
    ``refine`` overrides ``refine.enabled``. ``loaded``: ``model`` already loaded (by
    :func:`load_generation_model`; a catalogue's song process loads it once), used as it is.
    ``staged=False``: ``out`` is the caller's own fresh staging folder (the demo's), written
    directly; else the folder is staged and swapped in whole. ``audio_as``: the song's path as
    result.json records it (the demo's music, which moves with its staged folder). The returned
    motion is decoded once (``render.decode``, as ``export --bvh`` decodes ``best.npy``): the
    body's Beat Alignment Score in result.json (``inference.on_beat``), the report's player and
    the demo's BVH and MP4 all use that decoding, which is returned beside the result; so do
    ``bvh`` and ``mp4`` (``--bvh``/``--mp4``: also write the dance there, :func:`see_the_dance`;
    a path inside ``out`` is written into the staged folder, so it is swapped in with it)."""
    if (features is None) == (audio is None):
        raise ConfigError("give exactly one of --features PHRASE.audio.npz or --audio FILE")
    if edit is not None:
        _check_edit(edit, out, audio)
    if staged:
        check_generation_target(out)  # before any work: a generation is never lost to its folder
    sampling = sampling_with(settings.sampling, **overrides, return_all=True)
    if loaded is None:
        loaded = load_generation_model(model, settings.device)
    from cc_motiongen.inference.sampler import SpeculativeSampler

    settings = with_refine(settings, refine)
    # return_all: the record lists every candidate; store_all decides which motions are kept
    sampler = SpeculativeSampler.from_model(loaded, settings)
    extra: dict[str, Any] = {}
    if features is not None:
        result, condition = _generate_phrase(sampler, features, settings, sampling)
    elif edit is not None:
        assert audio is not None  # checked by _check_edit
        result, condition, extra["edit"] = _generate_edit(sampler, audio, settings, sampling, edit)
    else:
        assert audio is not None  # exactly one of the two, checked above
        result, condition = _generate_song(sampler, audio, settings, sampling)
    info: dict[str, Any] = {
        "input": input_record(features, audio, audio_as),
        "model": {"path": str(loaded.source or model), "step": loaded.step},
        # the timesteps: the model's spacing unless the settings set one (from_model)
        "sampling": {
            **sampling.model_dump(),
            "timestep_spacing": sampler.diffusion.config.timestep_spacing,
        },
        **{name: getattr(settings, name).model_dump() for name in RECORDED_SECTIONS},
        **extra,
    }
    from cc_motiongen.inference.on_beat import with_body_beats
    from cc_motiongen.render.decode import decode_motion

    best = result.best.motion.astype("float32")  # as best.npy holds it (export decodes that)
    decoded = decode_motion(best, sampler.fps, source=str(out))
    result = with_body_beats(result, decoded, condition)
    views = Views(Path(out), bvh, mp4, None if audio is None else Path(audio))
    if not staged:
        _write_folder(Path(out), result, condition, store_all, info, report, decoded, views)
        return result, decoded
    with staged_generation(out) as staging:  # replaces an earlier folder as a whole
        _write_folder(staging, result, condition, store_all, info, report, decoded, views)
    return result, decoded


@dataclass(frozen=True)
class Views:
    """Where ``--bvh`` / ``--mp4`` write (None: not asked for), the folder they are named
    against, and the song the MP4 carries."""

    out: Path
    bvh: Path | None
    mp4: Path | None
    music: Path | None

    def into(self, folder: Path, path: Path | None) -> Path | None:
        """``path``, or its place inside ``folder`` when it lies inside :attr:`out` (staged)."""
        if path is None or not path.resolve().is_relative_to(self.out.resolve()):
            return path
        return folder / path.resolve().relative_to(self.out.resolve())


def _write_folder(
    folder: Path,
    result: GenerationResult,
    condition: AudioCondition,
    store_all: bool,
    info: dict[str, Any],
    report: bool,
    decoded: DecodedMotion,
    views: Views,
) -> None:
    write_generation(folder, result, condition, store_all=store_all, info=info)
    if views.bvh is not None or views.mp4 is not None:
        bvh, mp4 = views.into(folder, views.bvh), views.into(folder, views.mp4)
        see_the_dance(folder, decoded, bvh=bvh, mp4=mp4, report=report, music=views.music)
    elif report:  # the demo renders it after writing BVH and MP4 from the same decoding
        render_report(folder, decoded=decoded)


def see_the_dance(
    out: Path,
    motion: DecodedMotion,
    *,
    bvh: Path | None,
    mp4: Path | None,
    report: bool = True,
    music: Path | None = None,
) -> tuple[Path | None, Path | None]:
    """From one decoding of the folder's returned motion: the BVH, the MP4 (with ``music``, the
    song generated from; silent without one, as ``render``) and the report whose player shows
    it; the same files as ``export OUT --bvh`` and ``render OUT --mp4``. The MP4 is fed to
    ffmpeg from a thread while the BVH and the report are written, so its encoder works
    meanwhile (measured: docs/inference.md)."""
    from concurrent.futures import ThreadPoolExecutor

    from cc_motiongen.render.bvh_out import write_bvh
    from cc_motiongen.render.video import write_mp4

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="mp4") as pool:
        video = None if mp4 is None else pool.submit(write_mp4, mp4, motion, music)
        wrote_bvh = None if bvh is None else write_bvh(bvh, motion)
        if report:
            render_report(out, decoded=motion)
        wrote_mp4 = None if video is None else video.result()
    return wrote_bvh, wrote_mp4


def input_record(
    features: str | Path | None, audio: str | Path | None, audio_as: str | Path | None = None
) -> dict[str, Any]:
    """result.json's ``input``: the file generated from (recorded as ``audio_as`` when given)
    and its SHA-256 (an edit checks that it regenerates the same song)."""
    return {
        "features": _text(features),
        "audio": _text(audio_as or audio),
        "audio_sha256": None if audio is None else file_sha256(Path(audio)),
    }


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
) -> tuple[GenerationResult, AudioCondition, dict[str, Any]]:
    """The song analysed again, the earlier result read, the stretch regenerated."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.inference.edit import check_previous_grid, edit_song

    previous = load_generation(edit.source)  # refused unless it matches its manifest
    analysis = analyze_audio(audio, settings.audio)
    check_previous_grid(previous, edit.source, sampler.fps, analysis)
    done = edit_song(sampler, analysis, sampling, previous.best, edit)
    return done.result, done.condition, done.record


def summary_lines(
    result: GenerationResult,
    out: str | Path,
    *,
    bvh: Path | None = None,
    mp4: Path | None = None,
) -> list[str]:
    """What ``generate`` prints: the verdict, counts and where the time went, the files."""
    m = result.metrics
    refined = ""
    if result.phrases:
        refined = f", {sum(p.refined for p in result.phrases)} of {len(result.phrases)} phrases"
        refined += " refined"
    beat = result.body_beat
    on_beat = (
        []
        if beat is None
        else [f"on the beat: {beat.music_to_motion:.2f}, chance {beat.chance:.2f} (decoded body)"]
    )
    return [
        result.verdict.message,
        *on_beat,
        f"{m.num_samples} candidates, pass rate {m.sanity_pass_rate:.0%}{refined}, best score "
        f"{m.best_score:.3f}; time {m.total_time_s:.2f} s (diffusion {m.diffusion_time_s:.2f}, "
        f"validation {m.validation_time_s:.2f}, refinement {m.refinement_time_s:.2f})",
        f"wrote {out}/best.npy, candidates.npz, result.json, report.png, report.html",
        *(f"wrote {path}" for path in (bvh, mp4) if path is not None),
    ]


def _text(path: str | Path | None) -> str | None:
    return None if path is None else str(path)
