"""The audio front end: decoding, 163 features, tempo, beats, downbeats, phrases, featurize."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import librosa
import numpy as np
import pytest
import soundfile as sf
from inputs_data import read_track, tiled_loop, write_wav

from cc_motiongen.config import AudioConfig
from cc_motiongen.data.features import (
    analyze_audio,
    analyze_signal,
    compute_features,
    featurize,
    load_audio,
    slice_features,
    split_beats,
    split_phrases,
)
from cc_motiongen.data.synthetic import plan_music, render_music, synth_music
from cc_motiongen.data.tempo import track_beats
from cc_motiongen.errors import AudioError
from real_data import shared_data

SR = 22050
LOOP_BEATS = {  # beats per loop file (4/4 bars; SOURCE_AND_LICENSE.md of the loops folder)
    "loop_garzul": 16,
    "loop_mika": 16,
    "loop_safari": 16,
    "loop_tabla": 16,
    "loop_amen_full": 16,
    "loop_amen": 4,
    "loop_breakbeat": 4,
}
TEMPO_TOLERANCE = 0.02
CLICK_TOLERANCE_S = 0.020


def tone(seconds: float, sr: int = SR, freq: float = 440.0) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    return (0.3 * np.sin(2 * np.pi * freq * t)).astype(np.float32)


# ---------------------------------------------------------------- decoding and errors


@pytest.mark.parametrize(
    ("suffix", "fmt", "subtype"),
    [
        (".wav", "WAV", "PCM_16"),
        (".flac", "FLAC", "PCM_16"),
        (".ogg", "OGG", "VORBIS"),
        (".mp3", "MP3", "MPEG_LAYER_III"),
    ],
)
def test_every_supported_format_decodes_to_mono_at_the_configured_rate(
    tmp_path: Path, audio_cfg: AudioConfig, suffix: str, fmt: str, subtype: str
) -> None:
    stereo = np.stack([tone(2.0, 44100), tone(2.0, 44100, 220.0)], axis=1)
    path = tmp_path / f"clip{suffix}"
    sf.write(path, stereo, 44100, format=fmt, subtype=subtype)
    y = load_audio(path, audio_cfg)
    assert y.ndim == 1 and y.dtype == np.float32
    assert abs(y.size / audio_cfg.sample_rate - 2.0) < 0.06  # mp3 pads a frame
    assert 0.05 < float(np.sqrt(np.mean(y**2))) < 0.5


def test_unreadable_file_is_a_clear_audio_error(tmp_path: Path, audio_cfg: AudioConfig) -> None:
    bad = tmp_path / "notes.wav"
    bad.write_text("this is not audio")
    with pytest.raises(AudioError, match="cannot decode audio") as info:
        load_audio(bad, audio_cfg)
    assert "notes.wav" in str(info.value) and "WAV, OGG, FLAC or MP3" in str(info.value)


def test_missing_file_names_the_file(audio_cfg: AudioConfig, tmp_path: Path) -> None:
    with pytest.raises(AudioError, match="not found"):
        load_audio(tmp_path / "nope.ogg", audio_cfg)


def test_silent_audio_is_refused(tmp_path: Path, audio_cfg: AudioConfig) -> None:
    path = write_wav(tmp_path / "silence.wav", np.zeros(3 * SR, np.float32), SR)
    with pytest.raises(AudioError, match="silent") as info:
        load_audio(path, audio_cfg)
    assert "audio.silence_rms" in str(info.value)


def test_too_short_audio_is_refused(tmp_path: Path, audio_cfg: AudioConfig) -> None:
    path = write_wav(tmp_path / "blip.wav", tone(0.4), SR)
    with pytest.raises(AudioError, match="too short") as info:
        load_audio(path, audio_cfg)
    assert "0.400 s" in str(info.value)


def test_non_finite_audio_is_refused(tmp_path: Path, audio_cfg: AudioConfig) -> None:
    y = tone(2.0)
    y[100:110] = np.nan
    path = write_wav(tmp_path / "nan.wav", y, SR, subtype="FLOAT")
    with pytest.raises(AudioError, match="non-finite") as info:
        load_audio(path, audio_cfg)
    assert "10 non-finite samples" in str(info.value)


# ---------------------------------------------------------------- features


def test_features_are_163_channels_in_the_stack_order(audio_cfg: AudioConfig) -> None:
    y, _ = synth_music(1, 120.0, 6.0, SR)
    f = compute_features(y, audio_cfg)
    stacked = f.stack()
    assert stacked.shape == (1 + y.size // audio_cfg.hop_length, 163)
    assert np.isfinite(stacked).all()
    np.testing.assert_array_equal(stacked[:, f.MEL], f.mel)
    np.testing.assert_array_equal(stacked[:, f.RMS], f.rms)
    np.testing.assert_array_equal(stacked[:, f.ONSET], f.onset_strength)
    # log power mel in dB, RMS following the time-domain RMS, centroid in Hz
    assert f.mel.max() <= 80.0 and f.mel.max() - f.mel.min() <= 80.0 + 1e-3
    reference = librosa.feature.rms(y=y, frame_length=audio_cfg.n_fft)[0]  # time domain
    assert np.corrcoef(f.rms, reference)[0, 1] > 0.95
    assert 200.0 < float(np.median(f.spectral_centroid)) < audio_cfg.sample_rate / 2


def test_zero_crossing_rate_is_an_optional_164th_channel() -> None:
    cfg = AudioConfig(include_zcr=True, feature_dim=164)
    f = compute_features(tone(2.0), cfg)
    assert f.stack().shape[1] == 164
    assert abs(float(np.median(f.zcr)) - 2 * 440.0 / SR) < 0.01  # two crossings per period


def test_real_music_gives_163_equal_length_finite_channels(audio_cfg: AudioConfig) -> None:
    files = sorted(shared_data("music").glob("*.ogg"))
    assert files
    for path in files:
        f = compute_features(load_audio(path, audio_cfg), audio_cfg)
        stacked = f.stack()  # checks equal lengths and finiteness itself
        assert stacked.shape[1] == 163 and np.isfinite(stacked).all(), path.name
        assert {a.shape[0] for a in (f.mel, f.chroma, f.mfcc, f.rms)} == {f.frames}


def test_slice_features_cuts_frames_of_the_interval(audio_cfg: AudioConfig) -> None:
    f = compute_features(tone(4.0), audio_cfg)
    part = slice_features(f, 1.0, 2.5)
    assert part.frames == round(2.5 * f.fps) - round(1.0 * f.fps)
    np.testing.assert_array_equal(part.mel, f.mel[round(f.fps) : round(2.5 * f.fps)])


# ---------------------------------------------------------------- tempo and beats


@pytest.mark.parametrize("name", sorted(LOOP_BEATS))
def test_tiled_loop_tempo_is_within_two_percent_of_its_length(
    audio_cfg: AudioConfig, name: str
) -> None:
    y, length = tiled_loop(shared_data("loops") / f"{name}.flac", SR, 30.0)
    truth = 60.0 * LOOP_BEATS[name] / length
    tempo = track_beats(y, audio_cfg).tempo
    assert abs(tempo / truth - 1.0) < TEMPO_TOLERANCE, (name, tempo, truth)


@pytest.mark.parametrize("tempo", [80.0, 91.0, 104.0, 117.0, 131.0, 146.0, 160.0])
def test_synthesised_drums_tempo_is_within_two_percent_across_80_to_160(
    audio_cfg: AudioConfig, tempo: float
) -> None:
    y, _ = synth_music(int(tempo), tempo, 20.0, SR)
    assert abs(track_beats(y, audio_cfg).tempo / tempo - 1.0) < TEMPO_TOLERANCE


def test_swing_and_drift_do_not_move_the_tempo(audio_cfg: AudioConfig) -> None:
    plans = [p for p in (plan_music(s, duration=20.0) for s in range(40)) if p.swing and p.drift]
    assert plans, "no plan with both swing and drift among 40 seeds"
    plan = plans[0]
    y, _ = render_music(plan, SR)
    assert abs(track_beats(y, audio_cfg).tempo / plan.tempo - 1.0) < TEMPO_TOLERANCE


@pytest.mark.parametrize("tempo", [72.0, 118.0, 151.0])
def test_click_track_beats_are_within_20_ms(audio_cfg: AudioConfig, tempo: float) -> None:
    truth = np.arange(0.4, 14.0, 60.0 / tempo)
    y = librosa.clicks(times=truth, sr=SR, length=int(14.5 * SR)).astype(np.float32)
    beats = track_beats(y, audio_cfg).beat_times
    errors = np.min(np.abs(beats[:, None] - truth[None, :]), axis=1)
    assert errors.max() < CLICK_TOLERANCE_S, errors.max()
    assert beats.size >= 0.9 * truth.size


def test_clicks_at_60_bpm_are_not_doubled_without_onsets_between(audio_cfg: AudioConfig) -> None:
    truth = np.arange(0.3, 20.0, 1.0)
    y = librosa.clicks(times=truth, sr=SR, length=20 * SR).astype(np.float32)
    assert abs(track_beats(y, audio_cfg).tempo - 60.0) < 1.0


def test_downbeat_is_found_by_onset_strength_not_assumed_first(audio_cfg: AudioConfig) -> None:
    plan = plan_music(5, 112.0, 20.0, pickup=3)
    y, beats = render_music(plan, SR)
    analysis = analyze_signal(y, audio_cfg)
    true_downbeat = beats[plan.pickup_beats]
    assert analysis.downbeat_index != 0  # the first tracked beat is a pickup
    assert abs(analysis.bar_times[0] - true_downbeat) < 0.03


# ---------------------------------------------------------------- phrases


def test_phrases_cover_the_file_with_lead_in_and_tail_of_their_own() -> None:
    beats = 1.3 + 0.5 * np.arange(40)  # 120 bpm, first downbeat at beat 2 (2.3 s)
    spans = split_beats(
        beats, 2, 21.7, tempo=120.0, beats_per_bar=4, bars_per_phrase=2, min_phrase_s=0.5
    )
    assert spans[0].start_time == 0.0 and spans[-1].end_time == 21.7
    for a, b in itertools.pairwise(spans):
        assert a.end_time == b.start_time
    assert [s.kind for s in spans[:2]] == ["lead_in", "phrase"]
    assert spans[0].end_time == pytest.approx(2.3) and spans[0].num_bars == 0
    np.testing.assert_allclose(spans[0].beat_times, [1.3, 1.8])  # its pickups
    full = [s for s in spans if s.kind == "phrase"]
    assert all(s.num_bars == 2 and s.duration == pytest.approx(4.0) for s in full)
    assert len(full) == 4 and spans[-1].kind == "tail"
    for s in spans[1:]:
        assert s.beat_times[0] == pytest.approx(0.0)  # every phrase but the lead-in: bar line
        assert s.beat_times.max() < s.duration


def test_short_lead_in_and_tail_join_their_neighbours() -> None:
    beats = 0.2 + 0.5 * np.arange(32)  # downbeat at 0.2 s, last beat 15.7 s
    spans = split_beats(
        beats, 0, 16.1, tempo=120.0, beats_per_bar=4, bars_per_phrase=4, min_phrase_s=0.5
    )
    assert [s.kind for s in spans] == ["phrase", "tail"]  # the file ends before its bar line
    assert spans[0].start_time == 0.0 and spans[-1].end_time == 16.1
    assert spans[0].beat_times[0] == pytest.approx(0.2)


def test_featurize_writes_the_on_disk_format_with_tempo_and_beats(tmp_path: Path) -> None:
    cfg = AudioConfig()
    plan = plan_music(11, 125.0, 22.0, pickup=2)
    y, beats = render_music(plan, SR)
    song = write_wav(tmp_path / "song.wav", y, SR)
    folder = featurize(song, tmp_path / "out", cfg, bars_per_phrase=2)
    phrases = read_track(folder)
    meta = phrases[0].meta
    assert meta["track_id"] == "song" and abs(meta["tempo"] / 125.0 - 1) < TEMPO_TOLERANCE
    assert phrases[0].entry["num_bars"] == 0  # the pickup lead-in
    assert phrases[-1].entry["end_time"] == pytest.approx(y.size / SR, abs=1e-5)
    total = sum(p.audio["rms"].shape[0] for p in phrases)
    assert abs(total - (1 + y.size // cfg.hop_length)) <= len(phrases)
    for p in phrases:
        assert p.motion is None and set(p.audio) >= {"mel", "chroma", "mfcc", "beat_times"}
        np.testing.assert_allclose(p.audio["beat_times"], p.beats, atol=1e-6)
        assert p.audio["mel"].shape == (p.audio["rms"].shape[0], 128)
    bars_in_song = [p.entry["start_time"] + p.beats[0] for p in phrases[1:]]
    np.testing.assert_allclose(bars_in_song[0], beats[2], atol=0.03)


def test_analysis_in_memory_matches_the_split(audio_cfg: AudioConfig) -> None:
    path = shared_data("music") / "sorohanro_-_solo-trumpet-06.ogg"
    analysis = analyze_audio(path, audio_cfg)
    assert analysis.features.stack().shape[1] == 163
    again = split_phrases(analysis, audio_cfg.bars_per_phrase)
    assert [(s.start_time, s.end_time, s.num_bars) for s in analysis.phrases] == [
        (s.start_time, s.end_time, s.num_bars) for s in again
    ]
    assert analysis.phrases[-1].end_time == pytest.approx(analysis.duration)


def test_featurize_cli_on_a_real_file(tmp_path: Path) -> None:
    path = shared_data("music") / "sorohanro_-_solo-trumpet-06.ogg"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cc_motiongen",
            "featurize",
            str(path),
            "--out",
            str(tmp_path),
            "--track-id",
            "trumpet",
            "--bars-per-phrase",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    meta = json.loads((tmp_path / "trumpet" / "metadata.json").read_text())
    assert meta["audio_fps"] == pytest.approx(SR / 512) and len(meta["phrases"]) >= 2
    assert "phrases, tempo" in done.stdout


def test_featurize_cli_reports_a_bad_file_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mp3"
    bad.write_bytes(b"\x00" * 64)
    done = subprocess.run(
        [sys.executable, "-m", "cc_motiongen", "featurize", str(bad), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith("error: cannot decode audio")


def test_audio_config_refuses_an_empty_preferred_tempo_range() -> None:
    from cc_motiongen.config import load_settings
    from cc_motiongen.errors import ConfigError

    with pytest.raises(ConfigError, match="prefer_min_bpm"):
        load_settings(audio={"prefer_min_bpm": 170.0})
    with pytest.raises(ConfigError, match="downbeat_low_mels"):
        load_settings(audio={"downbeat_low_mels": 200})
