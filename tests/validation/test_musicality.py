"""Musicality scorer: discriminates musical from unmusical motion, stays in [0, 1], no NaN."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cc_motiongen.config import MusicalityConfig
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.types import AudioCondition, AudioFeatures, MotionDim, MotionTrajectory
from cc_motiongen.validation.musicality import COMPONENTS, MusicalityScorer
from selection_latents import AUDIO_FPS, Song

FPS = 30.0


@pytest.fixture
def scorer() -> MusicalityScorer:
    return MusicalityScorer(MusicalityConfig())


def score(scorer, m, cond):
    return scorer.score(MotionTrajectory(m, FPS), cond)


def test_every_component_is_returned_in_unit_range(scorer, make_motion, make_condition):
    result = score(scorer, make_motion(), make_condition())
    assert tuple(result.components) == COMPONENTS
    assert all(0.0 <= v <= 1.0 for v in result.components.values())
    assert result.confidence == 1.0
    weights = np.array([getattr(scorer.config, f"w_{c}") for c in COMPONENTS])
    weighted = np.dot(weights / weights.sum(), list(result.components.values()))
    assert result.total == pytest.approx(result.confidence * weighted)


def test_accents_on_the_beat_beat_half_a_beat_late(scorer, make_motion, make_condition):
    cond = make_condition()
    on = score(scorer, make_motion(Song()), cond)
    off = score(scorer, make_motion(Song(beat0=0.25)), cond)  # half a beat at 120 bpm
    assert on.components["beat_alignment"] > 0.9 > 0.2 > off.components["beat_alignment"]
    assert on.components["onset_alignment"] > off.components["onset_alignment"]
    assert on.total > off.total


def test_own_music_scores_higher_than_another_tracks(scorer, make_motion, make_condition):
    mine, other = Song(), Song(tempo=97.0, beat0=0.1, energy_phase=2.0, arc_phase=2.5)
    m = make_motion(mine)
    own, foreign = score(scorer, m, make_condition(mine)), score(scorer, m, make_condition(other))
    assert own.total > foreign.total + 0.2
    assert own.components["energy_match"] > foreign.components["energy_match"]
    assert own.components["tension_arc"] > foreign.components["tension_arc"]


def test_constant_audio_gives_zero_confidence(scorer, make_motion, make_condition):
    cond = make_condition()
    flat = np.tile(cond.features[:1], (cond.features.shape[0], 1))
    result = score(scorer, make_motion(), dataclasses.replace(cond, features=flat))
    assert result.confidence == 0.0 and result.total == 0.0


def test_missing_beats_and_bars_lower_confidence(scorer, make_motion, make_condition):
    c = scorer.config
    cond = make_condition()
    no_bars = dataclasses.replace(cond, bar_times=np.array([]))
    nothing = dataclasses.replace(cond, beat_times=np.array([]), bar_times=np.array([]))
    m = make_motion()
    assert score(scorer, m, no_bars).confidence == pytest.approx(c.missing_bars_confidence)
    both = c.missing_beats_confidence * c.missing_bars_confidence
    assert score(scorer, m, nothing).confidence == pytest.approx(both)
    assert score(scorer, m, nothing).components["beat_alignment"] == 0.0


def test_energy_lag_is_reported_when_motion_follows_the_music(scorer, make_motion, make_condition):
    """Motion that reacts 0.2 s after the audio is found at a positive lag of 0.2 s."""
    song = Song(energy_freq=0.3)
    late = Song(energy_freq=0.3, energy_phase=-2 * np.pi * 0.3 * 0.2)  # energy 0.2 s later
    # 20 s, so the slow-down over the last beat hardly weighs on the correlation
    result = score(scorer, make_motion(late, frames=600), make_condition(song, duration=20.0))
    assert result.energy_lag_s == pytest.approx(0.2, abs=1.5 / FPS)
    assert result.components["energy_match"] > 0.8


def test_spiky_momentum_scores_lower_continuity(scorer, make_motion, make_condition):
    m = make_motion()
    spiky = m.copy()
    spiky[::3, MotionDim.MOMENTUM] += 1.0
    cond = make_condition()
    smooth_c = score(scorer, m, cond).components["momentum_continuity"]
    assert score(scorer, spiky, cond).components["momentum_continuity"] < smooth_c - 0.3


def test_slowing_into_the_bar_line_lands_better_than_speeding_up(
    scorer, make_motion, make_condition
):
    m = make_motion()
    rushed = m.copy()
    rushed[-15:, MotionDim.VELOCITY] *= 3.0
    cond = make_condition()
    landed = score(scorer, m, cond).components["phrase_landing"]
    assert landed > 0.5
    assert score(scorer, rushed, cond).components["phrase_landing"] < landed - 0.4


def test_ending_between_bar_lines_lands_worse(scorer, make_motion, make_condition):
    cond = make_condition(duration=9.0)
    on_bar = score(scorer, make_motion(frames=240), cond).components["phrase_landing"]
    off_bar = score(scorer, make_motion(frames=270), cond).components["phrase_landing"]
    assert on_bar > off_bar + 0.3


def test_score_batch_equals_score_one_at_a_time(scorer, make_motion, make_condition):
    rng = np.random.default_rng(5)
    batch = np.stack([make_motion(Song(beat0=b), seed=i) for i, b in enumerate((0, 0.1, 0.2))])
    batch = np.concatenate([batch, rng.normal(0, 1, (3, 240, 25))])
    batch[4, 9, 3] = np.nan
    cond = make_condition()
    results = scorer.score_batch(batch, FPS, cond)
    assert results == [score(scorer, m, cond) for m in batch]
    assert results[4].total == 0.0 and results[4].confidence == 0.0


def test_all_zero_weights_are_a_config_error():
    zero = {f"w_{c}": 0.0 for c in COMPONENTS}
    with pytest.raises(ConfigError, match="weights"):
        MusicalityScorer(MusicalityConfig(**zero))


def test_non_finite_audio_is_a_data_error(scorer, make_motion, make_condition):
    cond = make_condition()
    bad = cond.features.copy()
    bad[3, AudioFeatures.RMS] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        score(scorer, make_motion(), dataclasses.replace(cond, features=bad))


finite = st.floats(-1e6, 1e6, allow_nan=False, width=32)


@st.composite
def conditions(draw) -> AudioCondition:
    frames = draw(st.integers(2, 120))
    features = draw(arrays(np.float32, (frames, 163), elements=finite))
    beats = np.sort(draw(arrays(np.float64, draw(st.integers(0, 12)), elements=st.floats(-1, 6))))
    tempo = draw(st.one_of(st.none(), st.floats(30, 250)))
    return AudioCondition(features, AUDIO_FPS, tempo, beats, beats[::4])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    motion=arrays(
        np.float64,
        st.tuples(st.integers(1, 3), st.integers(8, 90), st.just(25)),
        elements=st.one_of(finite, st.sampled_from([np.nan, np.inf, 0.0])),
    ),
    cond=conditions(),
    fps=st.sampled_from([10.0, 30.0, 60.0]),
)
def test_components_stay_in_unit_range_and_nan_never_escapes(motion, cond, fps):
    results = MusicalityScorer(MusicalityConfig()).score_batch(motion, fps, cond)
    assert len(results) == motion.shape[0]
    for r in results:
        values = [r.total, r.confidence, r.energy_lag_s, r.tension_lag_s, *r.components.values()]
        assert np.isfinite(values).all()
        assert 0.0 <= r.total <= 1.0 and 0.0 <= r.confidence <= 1.0
        assert all(0.0 <= v <= 1.0 for v in r.components.values())


def test_corpus_motion_scores_higher_with_its_own_music(scorer, builtin_corpus):
    """Ground truth of the built-in corpus against another track's phrase of the same length."""
    phrases = [p for p in builtin_corpus if p.motion is not None and p.duration >= 4.0]
    wins, margins = 0, []
    for i, p in enumerate(phrases):
        q = next(r for r in phrases[i + 1 :] + phrases[:i] if r.track_id != p.track_id)
        frames = min(p.motion.shape[0], int(q.duration * p.motion_fps))
        m = p.motion[None, :frames]
        own = scorer.score_batch(m, p.motion_fps, p.to_condition())[0].total
        foreign = scorer.score_batch(m, p.motion_fps, q.to_condition())[0].total
        wins += own > foreign
        margins.append(own - foreign)
    assert len(phrases) >= 15
    assert wins / len(phrases) >= 0.85
    assert np.mean(margins) > 0.15


def test_lagged_correlation_matches_numpy_corrcoef_per_lag():
    """The running-sum correlations equal np.corrcoef of each lag's windows."""
    from cc_motiongen.validation.musicality import lagged_pearson

    rng = np.random.default_rng(11)
    motion, audio, lag = rng.normal(size=(3, 50)) + 5.0, rng.normal(size=50), 6
    window = 50 - 2 * lag
    got = lagged_pearson(motion, audio, lag)
    b = audio[lag : lag + window]
    for n in range(3):
        for j, k in enumerate(range(-lag, lag + 1)):
            a = motion[n, lag + k : lag + k + window]
            assert got[n, j] == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-12)
