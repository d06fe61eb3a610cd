"""Tempo estimation, beat tracking and downbeats (docs/inputs.md).

librosa's ``beat_track`` with its defaults quantises tempo in steps of about 2.5 % (hop 512) and
can lock onto a periodicity that is not the beat (3:2 or 4:3 of it on syncopated loops). Here:

1. an onset envelope at a finer hop (``audio.beat_hop_length``, ``audio.beat_n_fft``);
2. its autocorrelation read by a *metrical comb*: the mean autocorrelation at 1, 2, 4 and 8
   beat periods, so a candidate must explain the beat, the half bar, the bar and two bars. The
   best comb tempo is right up to an octave (x2, /2) on every loop and drum pattern we measured;
3. the octave is chosen by how well each beat grid explains the onsets: going from one octave to
   the next faster one adds a beat between every two; the faster octave is *valid* when those
   added grid points carry onsets (mean onset strength there >= ``audio.octave_min_strength``
   times the envelope mean). Among valid octaves the one in the preferred range
   [``prefer_min_bpm``, ``prefer_max_bpm``] (widened by ``octave_margin``) wins; when two are in
   it (only near 80 and 160), the faster wins only if its added beats are nearly as strong as the
   others (``octave_tie_ratio``); when none is in it, the one nearest the range;
4. the dynamic-programming beat tracker at that tempo (``beat_tightness``; Ellis 2007,
   :mod:`cc_motiongen.data.beat_tracker`, the beats of librosa's ``beat_track``);
5. the tempo refined by a least-squares line through the beat times against their beat numbers
   (skipped beats count as two), so its error is far below the envelope's frame step;
6. the downbeat: of the ``beats_per_bar`` beat classes, the one with the strongest onsets (full
   band plus the low mel bands, where kick and bass live), not simply the first beat;
7. the beat confidence: the metrical comb of step 2 at the tracked tempo, i.e. the mean
   normalised onset autocorrelation at 1, 2, 4 and 8 beat periods, in [0, 1]. Loops and music
   read 0.085-0.78, noise and speech-like signals 0.02-0.04; below ``audio.min_beat_confidence``
   (0.06) no steady beat was found (docs/data.md). A signal without onsets has none whatever
   its comb reads: a held tone or a drone's envelope is leakage and slow swells, periodic at
   every lag, so its comb reads up to 0.97. Its onset strength gives it away: a mean spectral
   flux of 0.16 dB or less (tones, drones, vibrato) where music reads 0.54 dB and more; below
   ``audio.min_onset_db`` (0.3 dB) the confidence is 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from cc_motiongen.config import AudioConfig
from cc_motiongen.data import beat_tracker, spectral

COMB_MULTIPLES = (1, 2, 4, 8)  # beat, half bar, bar, two bars (4/4 throughout the project)
COMB_SLACK_FRAMES = 1.5  # the comb reads the autocorrelation's maximum within +- this many lags
TEMPO_STEP_BPM = 0.25  # search grid of the comb; the beat-time fit refines far below it
GRID_TOLERANCE_S = 0.02  # an onset within +- this of a grid point counts for that point
OUTLIER_PERIODS = 0.25  # beat-fit residuals beyond this fraction of a period are dropped
MIN_FIT_BEATS = 4
WEAK_EDGE_FRACTION = 0.2  # edge beats weaker than this x the median beat are dropped


@dataclass(frozen=True)
class BeatTrack:
    """Tempo (bpm), beat times (seconds from the file start) and the first downbeat's index."""

    tempo: float
    beat_times: np.ndarray  # (K,)
    downbeat_index: int
    comb_tempo: float  # the comb's best tempo before the octave choice
    octaves: tuple[float, ...]  # the octave family that was considered
    confidence: float = 1.0  # how periodic the onsets are at the tempo, [0, 1] (step 7)

    def bar_times(self, beats_per_bar: int) -> np.ndarray:
        return self.beat_times[self.downbeat_index :: beats_per_bar]


@dataclass(frozen=True)
class OnsetEnvelopes:
    """Onset strength at the beat hop: full band and low bands, and their frame rate."""

    full: np.ndarray  # (N,)
    low: np.ndarray  # (N,)
    fps: float


def onset_envelopes(y: np.ndarray, audio: AudioConfig) -> OnsetEnvelopes:
    """Spectral-flux onset strength of ``y`` (mono, at ``audio.sample_rate``)."""
    sr, n_fft, hop = audio.sample_rate, audio.beat_n_fft, audio.beat_hop_length
    power = spectral.stft_magnitude(y, n_fft, hop) ** 2
    log_mel = spectral.log_mel(power, sr, n_fft, audio.n_mels)
    full = spectral.onset_strength(log_mel, n_fft, hop)
    low = spectral.onset_strength(log_mel[:, : audio.downbeat_low_mels], n_fft, hop)
    return OnsetEnvelopes(full, low, audio.sample_rate / audio.beat_hop_length)


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """Unbiased autocorrelation of the mean-removed series, normalised to 1 at lag 0."""
    x = x - x.mean()
    n = x.size
    spectrum = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(np.abs(spectrum) ** 2)[:n] / (n - np.arange(n))
    return ac / ac[0] if ac[0] > 0 else ac


def comb_scores(ac: np.ndarray, fps: float, tempi: np.ndarray) -> np.ndarray:
    """Metrical comb: mean autocorrelation at 1, 2, 4, 8 beat periods (lags under n/2)."""
    peak = maximum_filter1d(ac, int(2 * COMB_SLACK_FRAMES) + 1)
    periods = fps * 60.0 / tempi  # (T,) frames
    lags = periods[:, None] * np.asarray(COMB_MULTIPLES)[None, :]  # (T, K)
    usable = lags < ac.size / 2
    values = np.interp(lags, np.arange(ac.size), peak)
    counts = usable.sum(axis=1)
    total = np.where(usable, values, 0.0).sum(axis=1)
    return np.where(counts > 0, total / np.maximum(counts, 1), -np.inf)


def grid_strengths(onset: np.ndarray, fps: float, period: float) -> tuple[float, float]:
    """Onset strength (x mean) at the best-phased grid of ``period`` s and at its midpoints."""
    width = max(1, round(GRID_TOLERANCE_S * fps))
    env = maximum_filter1d(onset, 2 * width + 1) / max(float(onset.mean()), 1e-12)
    step = period * fps
    count = int((onset.size - 1) // step)
    if count < 1:
        return 0.0, 0.0
    phases = np.arange(int(np.ceil(step)))[:, None]
    idx = np.clip(
        np.round(phases + np.arange(count)[None, :] * step).astype(int), 0, onset.size - 1
    )
    means = env[idx].mean(axis=1)
    best = int(np.argmax(means))
    mid = np.clip(np.round(idx[best] + step / 2).astype(int), 0, onset.size - 1)
    return float(means[best]), float(env[mid].mean())


def choose_octave(
    onset: np.ndarray, fps: float, tempo: float, audio: AudioConfig
) -> tuple[float, tuple[float, ...]]:
    """Pick the beat level among the octaves of ``tempo`` (module docstring, step 3)."""
    family = sorted(
        tempo * 2.0**k for k in range(-4, 5) if audio.min_bpm <= tempo * 2.0**k <= audio.max_bpm
    )
    if not family:
        return tempo, (tempo,)
    valid = [family[0]]
    for faster in family[1:]:
        _, added = grid_strengths(onset, fps, 60.0 / (faster / 2.0))
        if added < audio.octave_min_strength:
            break
        valid.append(faster)
    low = audio.prefer_min_bpm * (1.0 - audio.octave_margin)
    high = audio.prefer_max_bpm * (1.0 + audio.octave_margin)
    preferred = [t for t in valid if low <= t <= high]
    if len(preferred) >= 2:
        slow, fast = preferred[-2], preferred[-1]
        existing, added = grid_strengths(onset, fps, 60.0 / slow)
        chosen = fast if added >= audio.octave_tie_ratio * existing else slow
    elif preferred:
        chosen = preferred[0]
    else:
        centre = np.sqrt(audio.prefer_min_bpm * audio.prefer_max_bpm)
        chosen = min(valid, key=lambda t: abs(np.log2(t / centre)))
    return chosen, tuple(family)


def estimate_tempo(envelopes: OnsetEnvelopes, audio: AudioConfig) -> tuple[float, float, tuple]:
    """Comb tempo, octave-resolved tempo and the octave family (module docstring, 2-3)."""
    tempi = np.arange(audio.min_bpm, audio.max_bpm + TEMPO_STEP_BPM / 2, TEMPO_STEP_BPM)
    scores = comb_scores(autocorrelation(envelopes.full), envelopes.fps, tempi)
    if not np.isfinite(scores).any():
        return audio.start_bpm, audio.start_bpm, (audio.start_bpm,)
    comb = float(tempi[int(np.argmax(scores))])
    tempo, family = choose_octave(envelopes.full, envelopes.fps, comb, audio)
    return comb, tempo, family


def beat_confidence(envelopes: OnsetEnvelopes, tempo: float, audio: AudioConfig) -> float:
    """The metrical comb at ``tempo`` (mean normalised onset autocorrelation at 1, 2, 4, 8 beat
    periods), clipped to [0, 1]: how periodic the onsets are; 0 without onsets (mean onset
    strength under ``audio.min_onset_db``; module docstring, step 7)."""
    if float(envelopes.full.mean()) < audio.min_onset_db:
        return 0.0
    score = comb_scores(autocorrelation(envelopes.full), envelopes.fps, np.array([tempo]))[0]
    return float(np.clip(score, 0.0, 1.0)) if np.isfinite(score) else 0.0


def beat_numbers(beat_times: np.ndarray, period: float) -> np.ndarray:
    """Integer beat numbers of tracked beats; a gap of two periods is a skipped beat."""
    steps = np.maximum(1, np.round(np.diff(beat_times) / period))
    return np.concatenate([[0.0], np.cumsum(steps)])


def fit_tempo(beat_times: np.ndarray, tempo: float) -> float:
    """Tempo from a least-squares line of beat time against beat number, outliers dropped."""
    if beat_times.size < MIN_FIT_BEATS:
        return tempo
    period = 60.0 / tempo
    numbers = beat_numbers(beat_times, period)
    keep = np.ones(beat_times.size, dtype=bool)
    for _ in range(2):
        slope, intercept = np.polyfit(numbers[keep], beat_times[keep], 1)
        residual = np.abs(beat_times - (slope * numbers + intercept))
        keep = residual <= OUTLIER_PERIODS * period
        if keep.sum() < MIN_FIT_BEATS:
            break
    return 60.0 / slope if slope > 0 else tempo


def even_grid(onset: np.ndarray, fps: float, tempo: float, duration: float) -> np.ndarray:
    """Fallback beats when the tracker finds too few: the best-phased grid at ``tempo``."""
    period = 60.0 / tempo
    step = period * fps
    phases = np.arange(max(1, int(step)))
    count = max(1, int((onset.size - 1) // step))
    idx = np.clip(
        np.round(phases[:, None] + np.arange(count) * step).astype(int), 0, onset.size - 1
    )
    phase = int(np.argmax(onset[idx].mean(axis=1))) / fps
    return np.arange(phase, duration, period)


def choose_downbeat(envelopes: OnsetEnvelopes, beat_times: np.ndarray, beats_per_bar: int) -> int:
    """Index (< beats_per_bar) of the first downbeat: the beat class with the strongest onsets."""
    if beat_times.size < 2 * beats_per_bar:
        return 0
    width = max(1, round(GRID_TOLERANCE_S * envelopes.fps))
    frames = np.clip(np.round(beat_times * envelopes.fps).astype(int), 0, envelopes.full.size - 1)
    strength = np.zeros(beat_times.size)
    for env in (envelopes.full, envelopes.low):
        peak = maximum_filter1d(env, 2 * width + 1)
        strength += peak[frames] / max(float(env.mean()), 1e-12)
    classes = np.arange(beat_times.size) % beats_per_bar
    means = [strength[classes == k].mean() for k in range(beats_per_bar)]
    return int(np.argmax(means))


def trim_weak_edges(envelopes: OnsetEnvelopes, beat_times: np.ndarray) -> np.ndarray:
    """Drop leading and trailing beats without an onset (the tracker pads to the file ends)."""
    if beat_times.size == 0:
        return beat_times
    width = max(1, round(GRID_TOLERANCE_S * envelopes.fps))
    peak = maximum_filter1d(envelopes.full, 2 * width + 1)
    frames = np.clip(np.round(beat_times * envelopes.fps).astype(int), 0, peak.size - 1)
    strong = peak[frames] >= WEAK_EDGE_FRACTION * np.median(peak[frames])
    if not strong.any():
        return beat_times
    first, last = np.flatnonzero(strong)[[0, -1]]
    return beat_times[first : last + 1]


def track_beats(y: np.ndarray, audio: AudioConfig) -> BeatTrack:
    """Tempo, beat times and downbeat of a mono signal at ``audio.sample_rate``."""
    envelopes = onset_envelopes(y, audio)
    comb, tempo, family = estimate_tempo(envelopes, audio)
    duration = y.size / audio.sample_rate
    frames = beat_tracker.track(envelopes.full, envelopes.fps, tempo, audio.beat_tightness)
    beats = frames * audio.beat_hop_length / audio.sample_rate
    beats = trim_weak_edges(envelopes, np.asarray(beats, dtype=np.float64))
    beats = beats[(beats - audio.beat_latency_s >= 0.0) & (beats < duration)]
    if beats.size < MIN_FIT_BEATS:
        beats = even_grid(envelopes.full, envelopes.fps, tempo, duration) + audio.beat_latency_s
    tempo = fit_tempo(beats, tempo)
    downbeat = choose_downbeat(envelopes, beats, audio.beats_per_bar)  # in envelope time
    beats = beats - audio.beat_latency_s  # the envelope peaks this late after the onset
    confidence = beat_confidence(envelopes, tempo, audio)
    return BeatTrack(float(tempo), beats, downbeat, comb, family, confidence)
