"""What inference and scoring are conditioned on: an :class:`AudioCondition`.

Two sources, one shape of result:

* :func:`stored_phrase`: a stored ``ROOT/TRACK/PHRASE.audio.npz``, read through the data layer
  (strict checks; beat times from the file or the track's ``metadata.json``, an even grid from
  the tempo otherwise); ``.to_condition()`` gives its condition;
* :func:`song_condition`: an analysed song (``data.features.analyze_audio``), whole or a span of
  it; a song's phrases are spans, times relative to the span's start.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cc_motiongen.config import Settings
from cc_motiongen.data.features import SongAnalysis, slice_features
from cc_motiongen.data.loader import AUDIO_SUFFIX, PhraseLoader, PhraseRef
from cc_motiongen.errors import DataError
from cc_motiongen.paths import check_input_file
from cc_motiongen.types import AudioCondition, PhraseData


def stored_phrase(path: str | Path, settings: Settings) -> PhraseData:
    """The phrase of ``ROOT/TRACK/PHRASE.audio.npz``, listed in its track's metadata.json."""
    path = check_input_file(path, "features file", expected=f"ROOT/TRACK/*{AUDIO_SUFFIX}")
    if not path.name.endswith(AUDIO_SUFFIX):
        raise DataError(
            "not a stored phrase's features file (a song file is given with --audio)",
            file=path,
            expected=f"ROOT/TRACK/<phrase>{AUDIO_SUFFIX}",
            found=path.suffix or path.name,
        )
    track = path.resolve().parent
    if not (track / "metadata.json").is_file():
        raise DataError(
            "the phrase's track folder has no metadata.json (a phrase is read with its "
            "track's tempo, beats and phrase list)",
            file=track,
            expected=f"{track / 'metadata.json'} beside {path.name}",
            found="no metadata.json",
        )
    ref = PhraseRef(track.name, path.name[: -len(AUDIO_SUFFIX)])
    loader = PhraseLoader(track.parent, settings.audio, settings.data, settings.motion)
    if ref not in loader.refs:
        raise DataError(
            "phrase is not listed in its track's metadata.json",
            file=track / "metadata.json",
            key=ref.phrase_id,
        )
    return loader.load(loader.refs.index(ref))


def song_condition(
    analysis: SongAnalysis, span: tuple[float, float] | None = None
) -> AudioCondition:
    """The condition of ``span = (start, end)`` seconds of the song, beats and bars relative to
    ``start``; ``None``: the whole analysis, every feature frame kept."""
    start, end = span if span is not None else (0.0, math.inf)
    features = analysis.features if span is None else slice_features(analysis.features, *span)
    return AudioCondition(
        features=features.stack(),
        fps=features.fps,
        tempo=float(analysis.tempo),
        beat_times=_within(analysis.beat_times, start, end),
        bar_times=_within(analysis.bar_times, start, end),
    )


def _within(times: np.ndarray, start: float, end: float) -> np.ndarray:
    """Times in ``[start, end)``, relative to ``start``."""
    return times[(times >= start) & (times < end)] - start
