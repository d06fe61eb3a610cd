"""The corpus commands: ``featurize`` (a song's phrases, audio only), ``synth-data`` (the
built-in corpus; with ``--audio`` / ``--mocap`` tracks on real music) and ``encode-bvh``
(motion-capture takes as latents, paired with a song or alone). The work is in ``data``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cc_motiongen.commands.options import (
    ConfigOption,
    DurationOption,
    OffsetOption,
    TakeFpsOption,
    UnitScaleOption,
    check_tracks,
    echo,
    settings_for,
)
from cc_motiongen.errors import ConfigError
from cc_motiongen.paths import check_output_folder

if TYPE_CHECKING:
    from cc_motiongen.config import Settings


def featurize_command(
    audio_file: Annotated[Path, typer.Argument(help="A song: WAV, OGG, FLAC or MP3.")],
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write the track into.")],
    bars_per_phrase: Annotated[
        int | None,
        typer.Option("--bars-per-phrase", min=1, help="Bars per phrase [audio.bars_per_phrase]."),
    ] = None,
    track_id: Annotated[
        str | None, typer.Option("--track-id", help="Track id (default: from the file name).")
    ] = None,
    progress: Annotated[
        bool | None,
        typer.Option("--progress/--no-progress", help="Progress bar [long files only]."),
    ] = None,
    config: ConfigOption = None,
) -> None:
    """Featurize a song (163 channels), track its beats and bars, write its phrases (audio only)."""
    import json

    from cc_motiongen.data.features import featurize

    settings = settings_for(config)
    check_output_folder(out)
    folder = featurize(
        audio_file,
        out,
        settings.audio,
        track_id=track_id,
        bars_per_phrase=bars_per_phrase,
        progress=progress,
    )
    meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    echo(
        f"wrote {folder}: {len(meta['phrases'])} phrases, tempo {meta['tempo']:.2f} bpm, "
        f"{settings.audio.feature_dim} channels at {settings.audio.fps:.2f} frames/s"
    )


def synth_data_command(
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write.")],
    tracks: Annotated[int, typer.Option("--tracks", min=0, help="Synthesised tracks.")] = 64,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Corpus seed.")] = 0,
    duration: DurationOption = 30.0,
    wav: Annotated[
        bool, typer.Option("--wav", help="Also write each track's music as WAV.")
    ] = False,
    audio: Annotated[
        str | None, typer.Option("--audio", help="Real music (file, folder, gs://): add tracks.")
    ] = None,
    mocap: Annotated[
        Path | None, typer.Option("--mocap", help="With --audio: BVH takes re-timed to it.")
    ] = None,
    couplings: Annotated[
        int,
        typer.Option(
            "--couplings", min=1, help="With --audio: built-in dancers coupled to each file."
        ),
    ] = 1,
    config: ConfigOption = None,
) -> None:
    """Write the built-in corpus: synthesised music with motion latents coupled to it."""
    from cc_motiongen.data.synthetic import synth_corpus

    settings = settings_for(config)
    check_tracks(tracks, audio)
    check_output_folder(out)
    if audio is not None or mocap is not None:
        echo(synth_real_lines(audio, out, settings, seed=seed, mocap=mocap, couplings=couplings))
    if tracks == 0:  # real music only: nothing synthesised to report
        return
    folders = synth_corpus(
        out,
        settings.audio,
        settings.motion,
        tracks=tracks,
        seed=seed,
        duration=duration,
        write_wav=wav,
    )
    echo(f"wrote {len(folders)} tracks to {out}")


def encode_bvh_command(
    files: Annotated[list[Path], typer.Argument(help="BVH motion-capture takes.")],
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write the tracks into.")],
    audio: Annotated[
        Path | None, typer.Option("--audio", help="A song to pair with the takes (training pairs).")
    ] = None,
    offset: OffsetOption = 0.0,
    fps: TakeFpsOption = 30.0,
    unit_scale: UnitScaleOption = None,
    bars_per_phrase: Annotated[
        int | None,
        typer.Option("--bars-per-phrase", min=1, help="Bars per phrase [audio.bars_per_phrase]."),
    ] = None,
    skeleton: Annotated[
        str,
        typer.Option(
            "--skeleton", help="Joint map: auto, cmu, cc_base or mixamo (auto: by the names)."
        ),
    ] = "auto",
    mirror: Annotated[
        bool, typer.Option("--mirror", help="Also write each take's left-right mirror.")
    ] = False,
    config: ConfigOption = None,
) -> None:
    """Encode BVH takes (any humanoid skeleton, retargeted onto CMU's) into 25-channel latents;
    with --audio, write them as music pairs."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.data.mocap import encode_bvh, read_take

    settings = settings_for(config)
    check_output_folder(out)
    song = analyze_audio(audio, settings.audio) if audio is not None else None
    for file in files:
        read = read_take(file, fps, skeleton, unit_scale)  # parsed once, mirrored or not
        for mirrored in (False, True) if mirror else (False,):
            folder = encode_bvh(
                file,
                out,
                audio=settings.audio,
                fps=fps,
                song=song,
                offset=offset,
                unit_scale=unit_scale,
                bars_per_phrase=bars_per_phrase,
                skeleton=skeleton,
                mirrored=mirrored,
                read=read,
            )
            echo(f"wrote {folder}")
    if song is None:
        echo("note: motion-only tracks (no .audio.npz); pass --audio SONG to write training pairs")


def synth_real_lines(
    audio: str | None,
    out: str | Path,
    settings: Settings,
    *,
    seed: int,
    mocap: Path | None,
    couplings: int = 1,
) -> str:
    """The ``synth-data --audio/--mocap`` part of the command; returns what it prints: the
    tracks on real music, the capture takes re-timed to it, and what was skipped."""
    from cc_motiongen.data.synth_real import MOCAP_PREFIX, synth_real_corpus

    if audio is None:
        raise ConfigError("--mocap re-times the takes to real music: it needs --audio DIR")
    corpus = synth_real_corpus(
        audio, out, settings.audio, settings.motion, seed=seed, mocap=mocap, couplings=couplings
    )
    capture = sum(folder.name.startswith(MOCAP_PREFIX) for folder in corpus.folders)
    music = len(corpus.folders) - capture
    takes = f" and {capture} capture tracks re-timed to it" if mocap is not None else ""
    lines = [f"wrote {music} tracks on real music{takes} to {out}"]
    lines += [f"skipped {name}: {reason}" for name, reason in corpus.skipped]
    return "\n".join(lines)
