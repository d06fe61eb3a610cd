"""Audio front end: decoding, the 163-channel features, beats and phrases (docs/inputs.md).

``analyze_audio(path, audio)`` decodes a WAV/OGG/FLAC/MP3 file (soundfile, audioread as a
fallback), mixes it to mono, resamples it to ``audio.sample_rate`` and returns a
:class:`SongAnalysis`: the features of the whole file (128 log-power mel bands, 12 chroma,
20 MFCC, RMS, spectral centroid in Hz, onset strength, optional zero-crossing rate; one STFT,
``audio.hop_length``, all series the same length), the tempo, the beat times and the first
downbeat (:mod:`cc_motiongen.data.tempo`). ``split_phrases`` cuts it into phrases of N bars that
cover the whole file (a lead-in before the first downbeat and a tail after the last full phrase
are phrases of their own), and ``featurize`` writes them in the on-disk format of
docs/data.md (audio only).
"""

from __future__ import annotations

import itertools
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import soundfile as sf
from tqdm.auto import tqdm

from cc_motiongen.config import AudioConfig
from cc_motiongen.data import spectral
from cc_motiongen.data.tempo import BeatTrack, track_beats
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.errors import AudioError
from cc_motiongen.paths import check_input_file
from cc_motiongen.types import AudioFeatures, TimeSpan

SUPPORTED_FORMATS = ("wav", "ogg", "flac", "mp3")
STAGES = ("decode", "spectrogram", "features", "beats")
PHRASE_ID_FORMAT = "p{:03d}"
BEAT_EDGE_S = 1e-6  # a beat exactly at a phrase end belongs to the next phrase
BAR_LINE_TOLERANCE_S = 1e-3  # a file ending this close to a bar line ends a whole phrase
A440_TUNING = 0.0  # chroma bins at A = 440 Hz; estimating tuning costs a pitch track per file


@dataclass(frozen=True)
class PhraseSpan(TimeSpan):
    """One phrase of a song: seconds in the song, bars, beats relative to its start."""

    index: int
    kind: str  # "lead_in" (before the first downbeat), "phrase" (N bars) or "tail"
    start_time: float
    end_time: float
    num_bars: int
    beat_times: np.ndarray  # (K,) seconds from the phrase start
    tempo: float

    @property
    def phrase_id(self) -> str:
        return PHRASE_ID_FORMAT.format(self.index)


@dataclass(frozen=True)
class SongAnalysis:
    """The whole-song analysis kept in memory (``generate --audio`` uses it without files)."""

    features: AudioFeatures  # whole file, at audio.fps
    tempo: float  # bpm
    beat_times: np.ndarray  # (K,) seconds from the file start
    downbeat_index: int  # index into beat_times of the first downbeat
    duration: float  # seconds
    beats_per_bar: int = 4
    source: str | None = None
    phrases: tuple[PhraseSpan, ...] = field(default=())  # split at audio.bars_per_phrase
    beat_confidence: float = 1.0  # data/tempo.py step 7; < audio.min_beat_confidence: no beat

    @property
    def bar_times(self) -> np.ndarray:
        return self.beat_times[self.downbeat_index :: self.beats_per_bar]


# ---------------------------------------------------------------- decoding


def _decode(path: Path) -> tuple[np.ndarray, int]:
    """Samples ``(N, channels)`` float32 and the file's rate; soundfile, then audioread."""
    try:
        data, rate = sf.read(path, dtype="float32", always_2d=True)
        return data, int(rate)
    except (sf.LibsndfileError, RuntimeError, TypeError) as exc:
        libsndfile = str(exc)  # its word on the file ("malformed", ...) is the one to print
    try:
        return _audioread(path)
    except Exception as exc:  # audioread raises a zoo of types; all mean "cannot decode"
        detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise AudioError(
            f"cannot decode audio: {libsndfile} (fallback decoder: {detail})",
            file=path,
            expected="a WAV, OGG, FLAC or MP3 file",
            found=path.suffix or "no extension",
        ) from exc


def _audioread(path: Path) -> tuple[np.ndarray, int]:
    """What libsndfile cannot read, through audioread's backends (interleaved int16)."""
    with warnings.catch_warnings():  # its backends import modules Python 3.13 drops
        warnings.simplefilter("ignore", DeprecationWarning)
        import audioread

        with audioread.audio_open(str(path)) as source:
            pcm = b"".join(source)
            channels, rate = int(source.channels), int(source.samplerate)
    samples = np.frombuffer(pcm, dtype="<i2").astype(np.float32) / 32768.0
    return samples.reshape(-1, channels), rate


def validate_signal(y: np.ndarray, audio: AudioConfig, source: str | Path | None = None) -> None:
    """Refuse non-finite, too-short or silent mono audio with an error that says which."""
    bad = int(np.size(y) - np.isfinite(y).sum())
    if bad:
        raise AudioError(
            "audio has non-finite samples (NaN or infinity)",
            file=source,
            expected="finite",
            found=f"{bad} non-finite samples",
        )
    duration = y.size / audio.sample_rate
    if duration < audio.min_duration_s:
        raise AudioError(
            "audio is too short",
            file=source,
            expected=f">= {audio.min_duration_s} s (audio.min_duration_s)",
            found=f"{duration:.3f} s",
        )
    level = float(np.sqrt(np.mean(np.square(y, dtype=np.float64))))
    if level < audio.silence_rms:
        raise AudioError(
            "audio is silent",
            file=source,
            expected=f"RMS >= {audio.silence_rms} (audio.silence_rms)",
            found=f"RMS {level:.3g}",
        )


def load_audio(path: str | Path, audio: AudioConfig) -> np.ndarray:
    """Mono float32 samples at ``audio.sample_rate``, validated (:func:`validate_signal`)."""
    path = check_input_file(path, "audio file", AudioError, "a WAV, OGG, FLAC or MP3 file")
    data, rate = _decode(path)
    if data.size == 0:
        raise AudioError("audio file holds no samples", file=path, found="0 samples")
    mono = data.mean(axis=1)
    bad = int(mono.size - np.isfinite(mono).sum())
    if bad:  # check before resampling, which would smear NaN over the whole signal
        raise AudioError(
            "audio has non-finite samples (NaN or infinity)",
            file=path,
            expected="finite",
            found=f"{bad} non-finite samples",
        )
    if rate != audio.sample_rate:
        mono = spectral.resample(mono, rate, audio.sample_rate)
    mono = np.ascontiguousarray(mono, dtype=np.float32)
    validate_signal(mono, audio, path)
    return mono


# ---------------------------------------------------------------- features


def compute_features(y: np.ndarray, audio: AudioConfig) -> AudioFeatures:
    """The stacked 163-channel features from one STFT; every series has ``1 + N // hop``."""
    sr, n_fft, hop = audio.sample_rate, audio.n_fft, audio.hop_length
    magnitude = spectral.stft_magnitude(y, n_fft, hop)
    power = magnitude**2
    log_mel = spectral.log_mel(power, sr, n_fft, audio.n_mels)
    mfcc = spectral.mfcc(log_mel, audio.n_mfcc)
    chroma = spectral.chroma(power, sr, n_fft, audio.n_chroma, A440_TUNING)
    rms = spectral.rms(magnitude, n_fft)
    centroid = spectral.spectral_centroid(magnitude, sr, n_fft)
    onset = spectral.onset_strength(log_mel, n_fft, hop)
    zcr = spectral.zero_crossing_rate(y, n_fft, hop) if audio.include_zcr else None
    frames = magnitude.shape[0]

    def f32(series: np.ndarray) -> np.ndarray:
        return np.nan_to_num(np.asarray(series[:frames], dtype=np.float32))

    return AudioFeatures(
        mel=f32(log_mel),
        chroma=f32(chroma),
        mfcc=f32(mfcc),
        rms=f32(rms),
        spectral_centroid=f32(centroid),
        onset_strength=f32(onset),
        fps=audio.fps,
        zcr=None if zcr is None else f32(zcr),
    )


def slice_features(features: AudioFeatures, start: float, end: float) -> AudioFeatures:
    """Frames of ``[start, end)`` seconds (at least one frame)."""
    first = min(round(start * features.fps), features.frames - 1)
    last = max(first + 1, min(round(end * features.fps), features.frames))
    cut = slice(first, last)
    return replace(
        features,
        mel=features.mel[cut],
        chroma=features.chroma[cut],
        mfcc=features.mfcc[cut],
        rms=features.rms[cut],
        spectral_centroid=features.spectral_centroid[cut],
        onset_strength=features.onset_strength[cut],
        zcr=None if features.zcr is None else features.zcr[cut],
    )


# ---------------------------------------------------------------- analysis and phrases


def analyze_signal(
    y: np.ndarray,
    audio: AudioConfig,
    *,
    source: str | Path | None = None,
    progress: bool | None = None,
) -> SongAnalysis:
    """Features, tempo, beats, downbeat and phrases of a mono signal at ``audio.sample_rate``."""
    validate_signal(y, audio, source)
    duration = y.size / audio.sample_rate
    show = duration >= audio.progress_min_s if progress is None else progress
    name = Path(source).name if source is not None else "audio"
    with tqdm(total=len(STAGES), desc=f"featurize {name}", disable=not show, leave=False) as bar:
        bar.update(1)  # decoded (by the caller)
        features = compute_features(y, audio)
        bar.update(2)
        beats: BeatTrack = track_beats(y, audio)
        bar.update(1)
    analysis = SongAnalysis(
        features=features,
        tempo=beats.tempo,
        beat_times=beats.beat_times,
        downbeat_index=beats.downbeat_index,
        duration=duration,
        beats_per_bar=audio.beats_per_bar,
        source=None if source is None else str(source),
        beat_confidence=beats.confidence,
    )
    spans = split_phrases(analysis, audio.bars_per_phrase, min_phrase_s=audio.min_phrase_s)
    return replace(analysis, phrases=tuple(spans))


def analyze_audio(
    path: str | Path, audio: AudioConfig, *, progress: bool | None = None
) -> SongAnalysis:
    """Decode ``path`` and analyse the whole song in memory (no files written)."""
    return analyze_signal(load_audio(path, audio), audio, source=path, progress=progress)


def phrase_boundaries(
    bar_times: np.ndarray,
    bar_period: float,
    duration: float,
    bars_per_phrase: int,
    min_phrase_s: float,
) -> list[float]:
    """Phrase edges: 0, the first downbeat, every N bars, the end (short edge pieces merged)."""
    bars = bar_times[bar_times < duration]
    if bars.size and bars[-1] + bar_period <= duration + 1e-9:
        bars = np.append(bars, bars[-1] + bar_period)  # the closing bar line of the last bar
    edges = [0.0] + [float(b) for b in bars[::bars_per_phrase]] + [duration]
    edges = sorted(set(edges))
    if len(edges) > 2 and edges[1] - edges[0] < min_phrase_s:
        del edges[1]  # a lead-in too short to stand alone joins the first phrase
    if len(edges) > 2 and edges[-1] - edges[-2] < min_phrase_s:
        del edges[-2]  # likewise a tail joins the last phrase
    return edges


def _closed(end: float, bars: np.ndarray, bar_period: float, num_bars: int, wanted: int) -> bool:
    """Whether a last phrase is whole: ``wanted`` bars, ending on a (closing) bar line."""
    if num_bars < wanted or bars.size == 0:
        return False
    lines = np.append(bars, bars[-1] + bar_period)
    return bool(np.min(np.abs(lines - end)) < BAR_LINE_TOLERANCE_S)


def split_beats(
    beat_times: np.ndarray,
    downbeat_index: int,
    duration: float,
    *,
    tempo: float,
    beats_per_bar: int,
    bars_per_phrase: int,
    min_phrase_s: float,
) -> list[PhraseSpan]:
    """Phrases of ``bars_per_phrase`` bars covering ``[0, duration)``, from a beat list.

    Kinds: ``lead_in`` (before the first downbeat, 0 bars), ``phrase`` (N whole bars) and
    ``tail`` (the rest after the last whole phrase; ``num_bars`` counts the bar lines in it).
    A phrase's beats start at its first downbeat (a merged lead-in's pickups are left out), so
    ``beat_times[::beats_per_bar]`` of every phrase but the lead-in are its bar lines.
    """
    if bars_per_phrase < 1:
        raise ValueError(f"bars_per_phrase must be >= 1, found {bars_per_phrase}")
    beats = np.asarray(beat_times, dtype=np.float64)
    bars = beats[downbeat_index::beats_per_bar]
    period = float(np.median(np.diff(beats))) if beats.size > 1 else 60.0 / tempo
    edges = phrase_boundaries(bars, period * beats_per_bar, duration, bars_per_phrase, min_phrase_s)
    first_bar = float(bars[0]) if bars.size else 0.0
    spans = []
    for index, (start, end) in enumerate(itertools.pairwise(edges)):
        low = start if index or start >= first_bar else first_bar
        inside = beats[(beats >= low - BEAT_EDGE_S) & (beats < end - BEAT_EDGE_S)]
        num_bars = int(np.sum((bars >= start - BEAT_EDGE_S) & (bars < end - BEAT_EDGE_S)))
        local = 60.0 / float(np.median(np.diff(inside))) if inside.size > 1 else tempo
        kind = "phrase"
        if num_bars == 0 and index == 0:
            kind = "lead_in"
            inside = beats[(beats >= start) & (beats < end - BEAT_EDGE_S)]
        elif index == len(edges) - 2 and not _closed(
            end, bars, period * beats_per_bar, num_bars, bars_per_phrase
        ):
            kind = "tail"
        relative = np.clip(inside - start, 0.0, end - start)
        spans.append(PhraseSpan(index, kind, start, end, num_bars, relative, local))
    return spans


def split_phrases(
    analysis: SongAnalysis, bars_per_phrase: int, *, min_phrase_s: float = 0.5
) -> list[PhraseSpan]:
    """Phrases of ``bars_per_phrase`` bars covering the whole song, in order."""
    return split_beats(
        analysis.beat_times,
        analysis.downbeat_index,
        analysis.duration,
        tempo=analysis.tempo,
        beats_per_bar=analysis.beats_per_bar,
        bars_per_phrase=bars_per_phrase,
        min_phrase_s=min_phrase_s,
    )


def phrase_records(analysis: SongAnalysis, spans: list[PhraseSpan]) -> list[PhraseRecord]:
    """Audio-only records (no motion) of the spans, ready for :func:`write_track`."""
    return [
        PhraseRecord(
            phrase_id=span.phrase_id,
            start_time=span.start_time,
            end_time=span.end_time,
            num_bars=span.num_bars,
            audio=slice_features(analysis.features, span.start_time, span.end_time),
            motion=None,
            beat_times=span.beat_times,
            tempo=span.tempo,
        )
        for span in spans
    ]


def track_id_from_path(path: str | Path) -> str:
    """A valid track id from a file name: unsafe characters become ``_``."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(path).stem).strip("._-") or "track"
    return stem[:128]


def featurize(
    path: str | Path,
    out: str | Path,
    audio: AudioConfig,
    *,
    track_id: str | None = None,
    bars_per_phrase: int | None = None,
    progress: bool | None = None,
) -> Path:
    """Analyse ``path`` and write it under ``out`` as one audio-only track; return its folder."""
    analysis = analyze_audio(path, audio, progress=progress)
    bars = bars_per_phrase or audio.bars_per_phrase
    spans = split_phrases(analysis, bars, min_phrase_s=audio.min_phrase_s)
    return write_track(
        out,
        track_id or track_id_from_path(path),
        phrase_records(analysis, spans),
        tempo=analysis.tempo,
        audio_fps=audio.fps,
    )
