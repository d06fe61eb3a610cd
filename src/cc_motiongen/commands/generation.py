"""A generation (``inference.generation``) written as a folder with its report, and, with
``--bvh`` / ``--mp4``, the dance decoded once for them and the player: what ``generate``, a
catalogue's song and the demo write.

:func:`generate_to_folder` checks the request and the target before any work, generates
(:func:`~cc_motiongen.inference.generation.generate`), writes the folder (``output.folder``,
staged and swapped in whole unless the caller gives its own fresh staging folder) and renders
the report (``commands.report``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch-heavy: imported when generating, so a usage error answers at once
    from cc_motiongen.checkpoint.exported import LoadedModel
    from cc_motiongen.config import Settings
    from cc_motiongen.inference.edit import EditRequest
    from cc_motiongen.inference.generation import GenerateOptions, Generation
    from cc_motiongen.render.decode import DecodedMotion
    from cc_motiongen.results import GenerationResult


def generate_to_folder(
    out: str | Path,
    settings: Settings,
    options: GenerateOptions,
    *,
    features: str | Path | None = None,
    audio: str | Path | None = None,
    edit: EditRequest | None = None,
    loaded: LoadedModel | None = None,
    staged: bool = True,
    bvh: Path | None = None,
    mp4: Path | None = None,
) -> GenerationResult:
    """``cc-motiongen generate``: :func:`generate_and_decode` without the decoded motion it
    also returns."""
    return generate_and_decode(
        out,
        settings,
        options,
        features=features,
        audio=audio,
        edit=edit,
        loaded=loaded,
        staged=staged,
        bvh=bvh,
        mp4=mp4,
    )[0]


def generate_and_decode(
    out: str | Path,
    settings: Settings,
    options: GenerateOptions,
    *,
    features: str | Path | None = None,
    audio: str | Path | None = None,
    report: bool = True,
    edit: EditRequest | None = None,
    loaded: LoadedModel | None = None,
    staged: bool = True,
    audio_as: str | Path | None = None,
    bvh: Path | None = None,
    mp4: Path | None = None,
) -> tuple[GenerationResult, DecodedMotion]:
    """Generate (``inference.generation.generate``: ``features``, ``audio`` or ``edit``) and
    write the generation folder and its report. ``loaded``: the model already loaded (a
    catalogue's song process loads it once). ``staged=False``: ``out`` is the caller's own
    fresh staging folder (the demo's, a catalogue song's), written directly; else the folder
    is staged and swapped in whole. ``audio_as``: the song's path as result.json records it
    (the demo's music, which moves with its staged folder). The returned motion is decoded
    once: the body's Beat Alignment Score in result.json, the report's player and the demo's
    BVH and MP4 all use that decoding, which is returned beside the result; so do ``bvh`` and
    ``mp4`` (``--bvh``/``--mp4``: also write the dance there, :func:`see_the_dance`; a path
    inside ``out`` is written into the staged folder, so it is swapped in with it)."""
    from cc_motiongen.inference.generation import check_request, generate
    from cc_motiongen.output.folder import check_generation_target, staged_generation

    check_request(out, features=features, audio=audio, edit=edit)
    if staged:
        check_generation_target(out)  # before any work: a generation is never lost to its folder
    made = generate(
        settings,
        options,
        features=features,
        audio=audio,
        edit=edit,
        loaded=loaded,
        audio_as=audio_as,
        source=str(out),
    )
    views = Views(Path(out), bvh, mp4, None if audio is None else Path(audio))
    if not staged:
        _write_folder(Path(out), made, options.store_all, report, views)
        return made.result, made.decoded
    with staged_generation(out) as staging:  # replaces an earlier folder as a whole
        _write_folder(staging, made, options.store_all, report, views)
    return made.result, made.decoded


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
    folder: Path, made: Generation, store_all: bool, report: bool, views: Views
) -> None:
    from cc_motiongen.commands.report import render_report
    from cc_motiongen.output.folder import write_generation

    write_generation(folder, made.result, made.condition, store_all=store_all, info=made.info)
    if views.bvh is not None or views.mp4 is not None:
        bvh, mp4 = views.into(folder, views.bvh), views.into(folder, views.mp4)
        see_the_dance(folder, made.decoded, bvh=bvh, mp4=mp4, report=report, music=views.music)
    elif report:  # the demo renders it after writing BVH and MP4 from the same decoding
        render_report(folder, decoded=made.decoded)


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

    from cc_motiongen.commands.report import render_report
    from cc_motiongen.render.bvh_out import write_bvh
    from cc_motiongen.render.video import write_mp4

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="mp4") as pool:
        video = None if mp4 is None else pool.submit(write_mp4, mp4, motion, music)
        wrote_bvh = None if bvh is None else write_bvh(bvh, motion)
        if report:
            render_report(out, decoded=motion)
        wrote_mp4 = None if video is None else video.result()
    return wrote_bvh, wrote_mp4
