"""The phrases an evaluation runs on: a folder of music, or a corpus with ground-truth motion.

An :class:`EvalSet` is a named tuple of :class:`EvalPhrase` (condition, motion frames, ground
truth or None, the group it belongs to: a track or a file) plus the files it skipped and why.

* :func:`audio_dir_set`: every audio file of a folder, analysed and phrase-cut exactly as
  ``generate --audio`` cuts a song (``inference.song.song_spans``); a file that cannot be decoded
  or analysed, or has no steady beat (noise, speech: ``audio.min_beat_confidence``), is skipped
  with its reason, and a folder where nothing could be used is an error.
* :func:`data_set`: the phrases with motion of a corpus in the on-disk format (held-out tracks),
  optionally restricted to some tracks (a cross-validation fold); a root with no motion is an
  error.
* :func:`held_out_corpus`: the built-in corpus at a seed the bundled model never saw, written
  once under the output folder and reused.

Phrases are taken round-robin over groups (``pick_round_robin``), so a cap of ``max_phrases``
spreads over every track or file instead of exhausting the first one.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from cc_motiongen.config import Settings
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.errors import CCMGError, DataError
from cc_motiongen.inference.generation import frames_for
from cc_motiongen.inference.song import song_spans
from cc_motiongen.types import AudioCondition

AUDIO_SUFFIXES = (".wav", ".ogg", ".oga", ".flac", ".mp3", ".m4a", ".aif", ".aiff", ".opus")
HELD_OUT_SEED = 9001  # the bundled model's corpus uses seed 0 (configs/bundled.yaml)
DONE_MARKER = ".complete"  # written last: a corpus folder without it is rebuilt
T = TypeVar("T")


@dataclass(frozen=True)
class EvalPhrase:
    """One phrase to generate for: its condition, frames at the model's fps, ground truth."""

    name: str  # "<track>/<phrase>" or "<file>#<k>"
    group: str  # the track or file: mismatched music is taken from another group
    condition: AudioCondition
    frames: int
    truth: np.ndarray | None  # (frames, 25) physical, or None (real music has none)


@dataclass(frozen=True)
class Skipped:
    file: str
    reason: str


@dataclass(frozen=True)
class EvalSet:
    name: str  # "data" or "audio_dir"
    source: str
    phrases: tuple[EvalPhrase, ...]
    skipped: tuple[Skipped, ...]

    @property
    def has_ground_truth(self) -> bool:
        return bool(self.phrases) and all(p.truth is not None for p in self.phrases)

    def music_s(self, fps: float) -> float:
        """Seconds of music in the set (its phrases at the motion frame rate)."""
        return sum(p.frames for p in self.phrases) / fps


def pick_round_robin(groups: dict[str, list[T]], limit: int | None) -> list[T]:
    """First item of every group (sorted by name), then the second of every group, ...; at
    most ``limit`` items (None: all)."""
    order = [groups[name] for name in sorted(groups)]
    picked: list[T] = []
    depth = max((len(items) for items in order), default=0)
    for k in range(depth):
        picked += [items[k] for items in order if k < len(items)]
    return picked if limit is None else picked[:limit]


def audio_files(folder: Path) -> list[Path]:
    """The audio files of ``folder`` (by suffix), sorted; a missing folder is an error."""
    if not folder.is_dir():
        raise DataError("audio folder not found", file=folder, expected="a directory of music")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)


def audio_dir_set(
    folder: str | Path, settings: Settings, fps: float, max_phrases: int | None
) -> EvalSet:
    """Every audio file of ``folder`` phrase-cut as ``generate --audio`` does (no ground truth)."""
    folder = Path(folder)
    files = audio_files(folder)
    groups: dict[str, list[EvalPhrase]] = {}
    skipped: list[Skipped] = []
    for path in files:
        try:
            analysis = analyze_audio(path, settings.audio, progress=False)
        except (CCMGError, RuntimeError, ValueError, OSError) as exc:  # one bad file
            skipped.append(Skipped(path.name, _reason(exc)))
            continue
        level = settings.audio.min_beat_confidence
        if analysis.beat_confidence < level:  # noise, speech: no beat to dance to
            reason = (
                f"no steady beat (beat confidence {analysis.beat_confidence:.3f} < "
                f"audio.min_beat_confidence {level:g})"
            )
            skipped.append(Skipped(path.name, reason))
            continue
        groups[path.name] = [
            EvalPhrase(
                f"{path.name}#{k}",
                path.name,
                song_condition(analysis, (start, end)),
                frames_for(end - start, fps),
                None,
            )
            for k, (start, end, _) in enumerate(song_spans(analysis, fps))
        ]
    if not groups:
        found = f"{len(files)} audio files, none usable" if files else "no audio files"
        raise DataError(
            "no decodable music with a steady beat in the folder"
            + (f" ({'; '.join(f'{s.file}: {s.reason}' for s in skipped)})" if skipped else ""),
            file=folder,
            expected=f"music files ({', '.join(AUDIO_SUFFIXES)})",
            found=found,
        )
    phrases = pick_round_robin(groups, max_phrases)
    return EvalSet("audio_dir", str(folder), tuple(phrases), tuple(skipped))


def data_set(
    root: str | Path,
    settings: Settings,
    fps: float,
    max_phrases: int | None,
    tracks: Sequence[str] | None = None,
) -> EvalSet:
    """The phrases with motion of a corpus (only ``tracks`` when given), ground truth kept."""
    loader = PhraseLoader(str(root), settings.audio, settings.data, settings.motion)
    wanted = set(tracks) if tracks is not None else None
    groups: dict[str, list[int]] = {}
    for i, ref in enumerate(loader.refs):
        if (wanted is None or ref.track_id in wanted) and loader.has_motion(i):
            groups.setdefault(ref.track_id, []).append(i)
    if not groups:
        raise DataError(
            "no phrase with ground-truth motion to evaluate against",
            file=root,
            expected="<track>/<phrase>.motion.npy files (the on-disk format, docs/data.md)",
            found=f"{len(loader)} phrases, none with motion"
            + ("" if wanted is None else f" among tracks {sorted(wanted)}"),
        )
    phrases, skipped = [], []
    for i in pick_round_robin(groups, max_phrases):
        ref = loader.ref(i)
        try:
            phrases.append(_data_phrase(loader, i, fps))
        except CCMGError as exc:  # a corrupt phrase among good ones
            skipped.append(Skipped(f"{ref.track_id}/{ref.phrase_id}", _reason(exc)))
    return EvalSet("data", str(root), tuple(phrases), tuple(skipped))


def _data_phrase(loader: PhraseLoader, index: int, fps: float) -> EvalPhrase:
    phrase = loader.load(index)
    assert phrase.motion is not None  # listed with has_motion
    frames = frames_for(phrase.duration, fps)
    truth = phrase.motion if phrase.motion.shape[0] == frames else None
    name = f"{phrase.track_id}/{phrase.phrase_id}"
    return EvalPhrase(name, phrase.track_id, phrase.to_condition(), frames, truth)


def held_out_corpus(folder: Path, settings: Settings, tracks: int, seed: int) -> Path:
    """The built-in corpus of ``tracks`` tracks at ``seed`` under ``folder`` (built once)."""
    marker = folder / DONE_MARKER
    if marker.is_file() and marker.read_text() == f"{tracks} {seed}":
        return folder
    if folder.exists():  # an interrupted or different build: ours to replace
        shutil.rmtree(folder)
    synth_corpus(folder, settings.audio, settings.motion, tracks=tracks, seed=seed, progress=False)
    marker.write_text(f"{tracks} {seed}")
    return folder


def _reason(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
