"""The built-in corpus: every phrase meets the latent contract and follows its music."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from inputs_data import Phrase, read_track
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from cc_motiongen.config import AudioConfig, MotionConfig
from cc_motiongen.contract import angular_velocity, time_derivative
from cc_motiongen.data.synthetic import synth_music, synth_track
from cc_motiongen.types import MotionDim, resample_time

FPS = 30.0
SR = 22050


def phrases_of(corpus: dict[str, list[Phrase]]) -> list[Phrase]:
    return [p for track in corpus.values() for p in track]


def full_phrases(corpus: dict[str, list[Phrase]]) -> list[Phrase]:
    return [p for p in phrases_of(corpus) if p.entry["num_bars"] == 4]


def best_lagged_correlation(x: np.ndarray, y: np.ndarray, max_lag: int) -> tuple[float, int]:
    """Best Pearson correlation of x[t] with y[t - lag], lag in [0, max_lag] frames."""
    best = (-1.0, 0)
    for lag in range(max_lag + 1):
        a, b = x[lag:], y[: y.size - lag]
        best = max(best, (float(np.corrcoef(a, b)[0, 1]), lag))
    return best


# ---------------------------------------------------------------- shape of the corpus


def test_every_track_has_three_or_more_phrases_at_the_motion_fps(corpus) -> None:
    assert len(corpus) == 8
    for track, phrases in corpus.items():
        assert len(phrases) >= 3, track
        assert phrases[0].meta["motion_fps"] == FPS and 80 <= phrases[0].meta["tempo"] <= 160
        ends = [p.entry["end_time"] for p in phrases]
        starts = [p.entry["start_time"] for p in phrases]
        assert starts[0] == 0.0 and starts[1:] == ends[:-1]  # the phrases tile the track
        for p in phrases:
            assert p.motion.dtype == np.float32 and p.motion.shape[1] == 25
            assert abs(p.motion.shape[0] - p.entry["duration"] * FPS) <= 1
            assert abs(p.audio["rms"].shape[0] - p.entry["duration"] * SR / 512) <= 1


def test_derivatives_follow_the_latent_contract(corpus) -> None:
    for p in phrases_of(corpus):
        pos = p.motion[:, MotionDim.POSITION].astype(np.float64)
        vel = p.motion[:, MotionDim.VELOCITY].astype(np.float64)
        acc = p.motion[:, MotionDim.ACCELERATION].astype(np.float64)
        np.testing.assert_allclose(vel, time_derivative(pos, FPS), atol=1e-4)
        np.testing.assert_allclose(acc, time_derivative(vel, FPS), atol=1e-3)


def test_orientation_is_a_continuous_unit_quaternion_with_its_angular_velocity(corpus) -> None:
    for p in phrases_of(corpus):
        q = p.motion[:, MotionDim.QUATERNION].astype(np.float64)
        assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-5
        dots = np.sum(q[1:] * q[:-1], axis=1)
        assert dots.min() > 0.0  # sign-continuous
        assert np.degrees(2 * np.arccos(np.clip(dots, 0, 1))).max() < 20.0
        omega = p.motion[:, MotionDim.ANGULAR_VELOCITY]
        np.testing.assert_allclose(omega, angular_velocity(q, FPS), atol=1e-3)


def test_phase_is_the_beat_phase(corpus) -> None:
    for p in phrases_of(corpus):
        phase = p.motion[:, MotionDim.PHASE].astype(np.float64)
        assert phase.min() >= 0.0 and phase.max() < 1.0
        steps = np.diff(phase)
        assert np.all((steps >= 0) | (steps < -0.5))  # forward, except wrap-arounds
        beats = p.beats
        frames = np.round(beats * FPS).astype(int)
        frames = frames[frames < phase.size]
        near_zero = np.minimum(phase[frames], 1.0 - phase[frames])
        assert near_zero.max() < 0.5 * p.entry["tempo"] / 60.0 / FPS + 1e-3  # half a frame
        cycles = np.unwrap(phase * 2 * np.pi) / (2 * np.pi)
        rate = np.polyfit(np.arange(phase.size) / FPS, cycles, 1)[0]
        assert abs(rate / (p.entry["tempo"] / 60.0) - 1) < 0.03


def test_scalar_channels_stay_in_their_ranges(corpus) -> None:
    for p in phrases_of(corpus):
        m = p.motion
        assert m[:, MotionDim.TENSION].min() >= 0.0 and m[:, MotionDim.TENSION].max() <= 1.0
        assert m[:, MotionDim.STABILITY].min() > 0.0 and m[:, MotionDim.STABILITY].max() <= 1.0
        assert m[:, MotionDim.MOMENTUM].min() >= 0.0
        assert not m[:, MotionDim.RESERVED].any()
        assert np.abs(m).max() < 50.0


# ---------------------------------------------------------------- coupling to the music


def accent_grid(p: Phrase, style: str) -> np.ndarray:
    beats = p.beats
    if style == "double_time":
        return np.sort(np.concatenate([beats, beats[:-1] + 0.5 * np.diff(beats)]))
    return beats  # every style dips on every beat


def test_momentum_dips_fall_on_the_beats_where_the_body_slows(corpus) -> None:
    """Momentum is kinetic energy, so its dips are the body's speed dips: on the beats."""
    styles = set()
    for p in full_phrases(corpus):
        style = p.meta["style"]
        styles.add(style)
        momentum = p.motion[:, MotionDim.MOMENTUM].astype(np.float64)
        dips, _ = find_peaks(-momentum, prominence=0.1 * momentum.std())
        accents = accent_grid(p, style)
        period = 60.0 / p.entry["tempo"]
        off = np.min(np.abs(dips[:, None] / FPS - accents[None, :]), axis=1)
        assert np.mean(off < 0.15 * period + 1.0 / FPS) >= 0.9, (p.track, style)
        inner = p.beats[(p.beats > period) & (p.beats < p.motion.shape[0] / FPS - period)]
        missed = np.min(np.abs(inner[:, None] - dips[None, :] / FPS), axis=1)
        assert np.mean(missed < 0.15 * period + 1.0 / FPS) >= 0.9, (p.track, style)
    assert styles == {"every_beat", "every_other", "double_time"}


def test_speed_follows_rms_and_tension_follows_centroid(corpus) -> None:
    for track, phrases in corpus.items():
        speed = np.concatenate([np.linalg.norm(p.motion[:, 3:6], axis=1) for p in phrases])
        tension = np.concatenate([p.motion[:, MotionDim.TENSION] for p in phrases])
        rms = np.concatenate([resample_time(p.audio["rms"], p.motion.shape[0]) for p in phrases])
        centroid = np.concatenate(
            [resample_time(p.audio["spectral_centroid"], p.motion.shape[0]) for p in phrases]
        )
        beat = FPS * 60.0 / phrases[0].meta["tempo"]
        envelope = gaussian_filter1d(speed, beat)  # speed without its per-beat dips
        r, lag = best_lagged_correlation(envelope, gaussian_filter1d(rms, beat), 10)
        assert r > 0.3, (track, r)
        r, lag = best_lagged_correlation(tension, gaussian_filter1d(centroid, 0.25 * FPS), 10)
        assert r > 0.6 and lag <= 0.35 * FPS, (track, r, lag)


def test_motion_slows_at_each_phrase_end_on_the_bar_line(corpus) -> None:
    for p in full_phrases(corpus):
        speed = np.linalg.norm(p.motion[:, MotionDim.VELOCITY], axis=1)
        assert speed[-2:].mean() < 0.3 * speed.mean(), p.track
        bar = 4 * 60.0 / p.entry["tempo"]
        assert p.entry["duration"] == pytest.approx(4 * bar, rel=0.03)  # ends on its 5th bar line


def test_tracks_differ_pairwise(corpus) -> None:
    summaries = []
    for phrases in corpus.values():
        m = resample_time(phrases[1].motion.astype(np.float64), 64)
        summaries.append(m)
    scale = np.concatenate(summaries).std(axis=0) + 1e-6
    distances = [
        np.sqrt(np.mean(((a - b) / scale) ** 2)) for a, b in itertools.combinations(summaries, 2)
    ]
    assert min(distances) > 0.25 * float(np.median(distances)), sorted(distances)[:3]


# ---------------------------------------------------------------- determinism, API, CLI


def test_a_seed_gives_the_same_files_and_another_seed_others(tmp_path: Path) -> None:
    cfg, motion = AudioConfig(), MotionConfig()
    a = read_track(synth_track(tmp_path / "a", "t", 7, cfg, motion, duration=10.0))
    b = read_track(synth_track(tmp_path / "b", "t", 7, cfg, motion, duration=10.0))
    c = read_track(synth_track(tmp_path / "c", "t", 8, cfg, motion, duration=10.0))
    assert a[0].meta == b[0].meta and a[0].meta != c[0].meta
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.motion, y.motion)
        np.testing.assert_array_equal(x.audio["mel"], y.audio["mel"])


def test_synth_music_has_the_asked_length_and_downbeat_first_beats() -> None:
    y, beats = synth_music(3, 97.0, 9.5, SR)
    assert y.dtype == np.float32 and y.size == round(9.5 * SR)
    assert np.abs(y).max() <= 1.0 and float(np.sqrt(np.mean(y**2))) > 0.01
    assert beats.max() < 9.5 and beats[0] < 0.35
    np.testing.assert_allclose(np.diff(beats), 60.0 / 97.0, rtol=0.02)


def test_synth_data_cli_writes_tracks_and_wavs(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cc_motiongen",
            "synth-data",
            "--out",
            str(tmp_path),
            "--tracks",
            "2",
            "--seed",
            "1",
            "--duration",
            "8",
            "--wav",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["synth-0000", "synth-0001"]
    meta = json.loads((tmp_path / "synth-0001" / "metadata.json").read_text())
    assert (tmp_path / "synth-0001" / "synth-0001.wav").stat().st_size > 100_000
    assert len(meta["phrases"]) >= 3
