"""The built-in generator's motion on real music: ``synth-data --audio DIR``.

Each audio file of a folder, a single file or a ``gs://`` prefix (read through
:mod:`cc_motiongen.storage`, copied to a temporary folder first) is analysed by the real
front end (``features.analyze_audio``: features, tempo, beats, downbeat, bars, phrases), and
the built-in corpus's dancer (``synth_motion.synth_motion``) is coupled to that track's own
energy (RMS), spectral centroid, beats and phrase edges exactly as it is coupled to
synthesised music. The track is written in the on-disk format (``writer.write_track``) as
``real-<name>``, beside synthesised tracks in the same corpus folder.

With ``mocap`` (a folder of BVH takes), every take is also encoded re-timed to each track's
tracked beats (``mocap.encode_bvh`` with the song and ``retime``: the take played through a time
warp that puts its kinematic beats, the dips of its speed, on the track's beats, ``data.retime``)
and written as ``mocap-<take>-<name>``: further ground truth on real music. Files too short or
silent for the front end are skipped, each with the reason.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from cc_motiongen.config import AudioConfig, MotionConfig
from cc_motiongen.data.bvh import BvhTake
from cc_motiongen.data.features import (
    SongAnalysis,
    analyze_audio,
    phrase_records,
    track_id_from_path,
)
from cc_motiongen.data.mocap import encode_bvh, read_take
from cc_motiongen.data.synth_motion import ACCENT_STYLES, synth_motion
from cc_motiongen.data.writer import write_track
from cc_motiongen.errors import AudioError, ConfigError, DataError
from cc_motiongen.storage import failures, filesystem

AUDIO_SUFFIXES = (".wav", ".ogg", ".flac", ".mp3")
SEED_OFFSET = 7919  # real track k draws its dancer from seed * 100003 + SEED_OFFSET + k
COUPLING_SEED_STEP = 1009  # its coupling c (from 0) adds c * COUPLING_SEED_STEP
MOCAP_PREFIX = "mocap-"  # the track id of a capture take re-timed to a song: mocap-<take>-<song>


@dataclass(frozen=True)
class RealCorpus:
    """What ``synth-data --audio`` wrote, and the files it skipped with the reason."""

    folders: list[Path]
    skipped: list[tuple[str, str]]


@contextmanager
def local_audio(source: str | Path) -> Iterator[list[Path]]:
    """The audio files of a local file or folder, or of a ``gs://`` prefix copied locally."""
    text = str(source)
    if "://" not in text:
        path = Path(text)
        if path.is_file():
            yield [path]
            return
        if not path.is_dir():
            raise DataError("audio source not found", file=text, expected="a file or folder")
        yield sorted(p for p in path.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)
        return
    with tempfile.TemporaryDirectory(prefix="ccmg-audio-") as tmp:
        with failures("copy the audio", text, DataError):
            fs, root = filesystem(text)
            names = fs.ls(root, detail=False)
            local = []
            for name in sorted(p for p in names if p.lower().endswith(AUDIO_SUFFIXES)):
                target = Path(tmp) / Path(name).name
                fs.get(name, str(target))
                local.append(target)
        yield local


def synth_real_track(
    analysis: SongAnalysis, root: str | Path, track_id: str, seed: int, motion: MotionConfig
) -> Path:
    """The built-in dancer on one analysed real track, written as ``track_id``."""
    spans = list(analysis.phrases)
    style = ACCENT_STYLES[seed % len(ACCENT_STYLES)]
    latents = synth_motion(
        seed,
        analysis.features,
        analysis.beat_times,
        [(s.start_time, s.end_time) for s in spans],
        analysis.beats_per_bar,
        pick=analysis.downbeat_index,
        fps=motion.fps,
        style=style,
    )
    records = [
        replace(record, motion=latent)
        for record, latent in zip(phrase_records(analysis, spans), latents, strict=True)
    ]
    return write_track(
        root,
        track_id,
        records,
        tempo=analysis.tempo,
        audio_fps=analysis.features.fps,
        motion_fps=motion.fps,
        style=style,
    )


def synth_real_corpus(
    source: str | Path,
    root: str | Path,
    audio: AudioConfig,
    motion: MotionConfig,
    *,
    seed: int = 0,
    mocap: str | Path | None = None,
    couplings: int = 1,
    progress: bool = True,
) -> RealCorpus:
    """Write ``real-<name>`` for every audio file of ``source`` (and the ``mocap`` takes
    re-timed to it); see the module docstring. ``couplings > 1`` couples that many of the
    built-in dancers (each its own seed) to every file: ``real-<name>``, ``real-<name>-2``, ..."""
    if couplings < 1:
        raise ConfigError(
            "each real file needs at least one coupled dancer",
            key="--couplings",
            expected=">= 1",
            found=couplings,
        )
    takes = sorted(Path(mocap).glob("*.bvh")) if mocap is not None else []
    if mocap is not None and not takes:
        raise DataError("no BVH takes in the mocap folder", file=mocap, expected="*.bvh")
    folders: list[Path] = []
    skipped: list[tuple[str, str]] = []
    read: dict[Path, tuple[BvhTake, float | None]] = {}  # each take parsed once
    with local_audio(source) as files:
        if not files:
            raise DataError("no audio files", file=source, expected=AUDIO_SUFFIXES)
        for k, path in enumerate(tqdm(files, desc="synth-data --audio", disable=not progress)):
            try:
                analysis = analyze_audio(path, audio, progress=False)
            except AudioError as exc:
                skipped.append((path.name, str(exc)))
                continue
            name = track_id_from_path(path)
            for c in range(couplings):
                track_seed = seed * 100003 + SEED_OFFSET + k + c * COUPLING_SEED_STEP
                track = f"real-{name}" if c == 0 else f"real-{name}-{c + 1}"
                folders.append(synth_real_track(analysis, root, track, track_seed, motion))
            folders += _mocap_tracks(takes, analysis, root, name, audio, motion, skipped, read)
    return RealCorpus(folders, skipped)


def _mocap_tracks(
    takes: list[Path],
    analysis: SongAnalysis,
    root: str | Path,
    name: str,
    audio: AudioConfig,
    motion: MotionConfig,
    skipped: list[tuple[str, str]],
    read: dict[Path, tuple[BvhTake, float | None]],
) -> list[Path]:
    """Every take encoded re-timed to the track's beats, ``mocap-<take>-<name>`` (``read``:
    the takes parsed so far, filled here)."""
    folders = []
    for take in takes:
        track_id = f"{MOCAP_PREFIX}{track_id_from_path(take)}-{name}"
        try:
            if take not in read:
                read[take] = read_take(take, motion.fps)
            folders.append(
                encode_bvh(
                    take,
                    root,
                    audio=audio,
                    fps=motion.fps,
                    song=analysis,
                    track_id=track_id,
                    retime=True,
                    read=read[take],
                )
            )
        except DataError as exc:  # a take longer than a short loop still encodes; shorter not
            skipped.append((f"{take.name} x {name}", str(exc)))
    return folders
