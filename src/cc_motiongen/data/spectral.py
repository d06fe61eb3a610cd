"""The audio front end's transforms in NumPy and SciPy: no JIT compiler on the path of generate.

Each function computes what the librosa 0.11 function of the same name computes with the
arguments the project uses (McFee et al., librosa: Audio and Music Signal Analysis in Python,
2015), so the features the bundled model was trained on are unchanged
(``tests/inputs/test_spectral.py`` compares every one with librosa's own). librosa compiles its
kernels with numba on import and first use, and caches them beside its sources; processes
compiling at once can leave that cache corrupt for every later process. Nothing here compiles.

One layout, time first as :class:`~cc_motiongen.types.AudioFeatures`: a spectrogram is
``(T, bins)`` with ``bins = 1 + n_fft // 2`` and ``T = 1 + N // hop`` for ``N`` samples (centred
frames, zero padding of ``n_fft // 2``), a series ``(T,)``; librosa's is the transpose.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.fft

STFT_BLOCK_FRAMES = 2048  # frames transformed at once: bounded memory on long songs
TOP_DB = 80.0  # power_to_db's floor below the peak
AMIN = 1e-10  # power_to_db's smallest power
ZCR_THRESHOLD = 1e-10  # |sample| below this counts as zero (zero_crossings)
OCTAVE_CENTRE, OCTAVE_WIDTH = 5.0, 2.0  # chroma's Gaussian weighting over octaves


def stft_magnitude(y: np.ndarray, n_fft: int, hop: int) -> np.ndarray:
    """``(1 + N // hop, 1 + n_fft // 2)`` float32 |STFT| of mono ``y``: periodic Hann window,
    frames centred by ``n_fft // 2`` zeros each side (``librosa.stft`` defaults)."""
    padded = np.pad(np.asarray(y, dtype=np.float32), n_fft // 2)
    frames = 1 + (padded.size - n_fft) // hop
    window = (0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n_fft) / n_fft)).astype(np.float32)
    view = np.lib.stride_tricks.sliding_window_view(padded, n_fft)[::hop][:frames]
    out = np.empty((frames, 1 + n_fft // 2), dtype=np.float32)
    for start in range(0, frames, STFT_BLOCK_FRAMES):
        block = view[start : start + STFT_BLOCK_FRAMES] * window
        out[start : start + block.shape[0]] = np.abs(scipy.fft.rfft(block, axis=1))
    return out


def _hz_to_mel(hz: np.ndarray | float) -> np.ndarray:
    """Slaney's mel scale: linear below 1 kHz, logarithmic above."""
    hz = np.asarray(hz, dtype=np.float64)
    linear = hz / (200.0 / 3)
    log = 15.0 + np.log(np.maximum(hz, 1e-12) / 1000.0) / (np.log(6.4) / 27.0)
    return np.where(hz >= 1000.0, log, linear)


def _mel_to_hz(mel: np.ndarray) -> np.ndarray:
    linear = (200.0 / 3) * mel
    log = 1000.0 * np.exp((np.log(6.4) / 27.0) * (mel - 15.0))
    return np.where(mel >= 15.0, log, linear)


@lru_cache(maxsize=8)
def mel_filters(sr: int, n_fft: int, n_mels: int) -> np.ndarray:
    """``(n_mels, 1 + n_fft // 2)`` float32 Slaney-normalised triangles from 0 to sr/2."""
    fft_hz = np.fft.rfftfreq(n_fft, 1.0 / sr)
    edges = _mel_to_hz(np.linspace(_hz_to_mel(0.0), _hz_to_mel(sr / 2.0), n_mels + 2))
    ramps = np.subtract.outer(edges, fft_hz)
    widths = np.diff(edges)
    lower = -ramps[:-2] / widths[:-1, None]
    upper = ramps[2:] / widths[1:, None]
    weights = np.maximum(0.0, np.minimum(lower, upper))
    weights *= (2.0 / (edges[2:] - edges[:-2]))[:, None]
    return weights.astype(np.float32)


@lru_cache(maxsize=8)
def chroma_filters(sr: int, n_fft: int, n_chroma: int, tuning: float) -> np.ndarray:
    """``(n_chroma, 1 + n_fft // 2)`` float32 chroma weights (Ellis's chromagram filters:
    Gaussian bumps per pitch class, unit L2 per FFT bin, weighted around octave 5, from C)."""
    hz = np.linspace(0, sr, n_fft, endpoint=False)[1:]
    a440 = 440.0 * 2.0 ** (tuning / n_chroma)
    bins = n_chroma * np.log2(hz / (a440 / 16))
    bins = np.concatenate(([bins[0] - 1.5 * n_chroma], bins))
    widths = np.concatenate((np.maximum(np.diff(bins), 1.0), [1.0]))
    distance = np.subtract.outer(bins, np.arange(n_chroma, dtype=np.float64)).T
    half = np.round(n_chroma / 2.0)
    distance = np.remainder(distance + half + 10 * n_chroma, n_chroma) - half
    weights = np.exp(-0.5 * (2 * distance / widths[None, :]) ** 2)
    weights /= _norm_or_one(np.sqrt(np.sum(weights**2, axis=0, keepdims=True)))
    weights *= np.exp(-0.5 * ((bins / n_chroma - OCTAVE_CENTRE) / OCTAVE_WIDTH) ** 2)[None, :]
    weights = np.roll(weights, -3 * (n_chroma // 12), axis=0)
    return np.ascontiguousarray(weights[:, : 1 + n_fft // 2], dtype=np.float32)


def _norm_or_one(length: np.ndarray | np.floating) -> np.ndarray:
    """Norms with those too small to divide by set to 1 (``librosa.util.normalize``)."""
    length = np.asarray(length)
    return np.where(length < np.finfo(length.dtype).tiny, 1.0, length)


def power_to_db(power: np.ndarray) -> np.ndarray:
    """``10 log10(power)`` (ref 1, floor ``AMIN``), clipped to :data:`TOP_DB` below the peak."""
    db = 10.0 * np.log10(np.maximum(AMIN, power))
    return np.maximum(db, db.max() - TOP_DB)


def log_mel(power: np.ndarray, sr: int, n_fft: int, n_mels: int) -> np.ndarray:
    """``(T, n_mels)`` log-power mel spectrogram of a ``(T, bins)`` power spectrogram."""
    return power_to_db(power @ mel_filters(sr, n_fft, n_mels).T)


def mfcc(log_mel_db: np.ndarray, n_mfcc: int) -> np.ndarray:
    """``(T, n_mfcc)``: the orthonormal DCT-II of the log mel bands, first ``n_mfcc``."""
    return scipy.fft.dct(log_mel_db, axis=1, type=2, norm="ortho")[:, :n_mfcc]


def chroma(power: np.ndarray, sr: int, n_fft: int, n_chroma: int, tuning: float) -> np.ndarray:
    """``(T, n_chroma)`` chroma of a power spectrogram, each frame scaled to a maximum of 1."""
    raw = power @ chroma_filters(sr, n_fft, n_chroma, tuning).T
    return raw / _norm_or_one(np.max(np.abs(raw), axis=1, keepdims=True))


def rms(magnitude: np.ndarray, n_fft: int) -> np.ndarray:
    """``(T,)`` root mean square energy per frame from the magnitude (Parseval, one-sided)."""
    x = magnitude.astype(np.float32) ** 2
    x[:, 0] *= 0.5
    if n_fft % 2 == 0:
        x[:, -1] *= 0.5
    return np.sqrt(2 * np.sum(x, axis=1) / n_fft**2)


def spectral_centroid(magnitude: np.ndarray, sr: int, n_fft: int) -> np.ndarray:
    """``(T,)`` magnitude-weighted mean frequency in Hz."""
    hz = np.fft.rfftfreq(n_fft, 1.0 / sr).astype(magnitude.dtype)
    return (magnitude @ hz) / _norm_or_one(np.sum(magnitude, axis=1, dtype=np.float64))


def onset_strength(log_mel_db: np.ndarray, n_fft: int, hop: int) -> np.ndarray:
    """``(T,)`` spectral flux: the mean over bands of the rise from the previous frame,
    delayed ``1 + n_fft // (2 hop)`` frames to the centred frames (``onset_strength``)."""
    rise = np.maximum(0.0, log_mel_db[1:] - log_mel_db[:-1]).mean(axis=1)
    delay = 1 + n_fft // (2 * hop)
    return np.concatenate([np.zeros(delay, dtype=rise.dtype), rise])[: log_mel_db.shape[0]]


def zero_crossing_rate(y: np.ndarray, frame_length: int, hop: int) -> np.ndarray:
    """``(T,)`` fraction of sign changes per centred frame (edge padding; the first sample of
    a frame never counts; |x| <= :data:`ZCR_THRESHOLD` is zero)."""
    padded = np.pad(y, frame_length // 2, mode="edge")
    padded = np.where(np.abs(padded) <= ZCR_THRESHOLD, 0.0, padded)
    change = np.signbit(padded[1:]) != np.signbit(padded[:-1])  # change[i]: i -> i + 1
    frames = 1 + (padded.size - frame_length) // hop
    counts = np.concatenate([[0], np.cumsum(change, dtype=np.int64)])
    starts = np.arange(frames) * hop
    return (counts[starts + frame_length - 1] - counts[starts]) / frame_length


def resample(y: np.ndarray, orig_sr: int, target_sr: int) -> np.ndarray:
    """``y`` at ``target_sr`` (SoX's high-quality resampler, ``soxr_hq``), of length
    ``ceil(N * target / orig)`` as ``librosa.resample``."""
    import soxr

    n = int(np.ceil(y.size * float(target_sr) / orig_sr))
    out = soxr.resample(y, orig_sr, target_sr, quality="soxr_hq")
    out = out[:n] if out.size >= n else np.pad(out, (0, n - out.size))
    return np.asarray(out, dtype=y.dtype)
