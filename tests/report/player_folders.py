"""Generation folders for the player tests, written by the real writer from the stub model
(tests/inference/stub_model.py): one phrase with every candidate kept and its music, and a song
of two phrases with its music."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import soundfile as sf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "inference"))

from inference_fixtures import PERIOD, condition
from stub_model import BANK, FRAMES, make_sampler, shifted_accents

from cc_motiongen.data.features import PhraseSpan, SongAnalysis
from cc_motiongen.inference.song import generate_song
from cc_motiongen.output.folder import write_generation
from cc_motiongen.output.record import GenerationInfo, InputRecord
from cc_motiongen.types import AudioFeatures

FPS = 30.0
MUSIC_RATE = 44100  # not the player's rate: the page's audio is resampled


def write_music(path: Path, seconds: float) -> Path:
    """A click on every beat of the fixtures' 120 bpm over a low tone, stereo, 44.1 kHz."""
    t = np.arange(round(seconds * MUSIC_RATE)) / MUSIC_RATE
    since = np.mod(t, PERIOD)
    tone = 0.2 * np.sin(2 * np.pi * 110.0 * t) + 0.5 * np.exp(-since / 0.02) * np.sin(
        2 * np.pi * 1000.0 * t
    )
    sf.write(path, np.stack([tone, 0.8 * tone], axis=1).astype(np.float32), MUSIC_RATE)
    return path


def phrase_folder(out: Path) -> Path:
    """One 4 s phrase, the whole bank kept (``--all``), with its music."""
    out.mkdir(parents=True, exist_ok=True)
    music = write_music(out / "music.wav", FRAMES / FPS)
    cond = condition()
    result = make_sampler(BANK, refine=True).generate(cond, FRAMES)
    info = GenerationInfo(InputRecord(audio=str(music)))
    return write_generation(out, result, cond, store_all=True, info=info)


def song_folder(out: Path) -> Path:
    """A song of two 4 s phrases (each one bank row long), with its music."""
    out.mkdir(parents=True, exist_ok=True)
    seconds = 2 * FRAMES / FPS
    music = write_music(out / "music.wav", seconds)
    cond = condition(seconds)
    spans = tuple(
        PhraseSpan(i, "phrase", i * seconds / 2, (i + 1) * seconds / 2, 2, np.array([]), 120.0)
        for i in range(2)
    )
    features = AudioFeatures.from_stacked(cond.features, cond.fps)
    analysis = SongAnalysis(features, 120.0, cond.beat_times, 0, seconds, phrases=spans)
    bank = [shifted_accents(0, 3), shifted_accents(2, 7)]
    sampler = make_sampler(bank, num_candidates=1, overlap_frames=0)
    song = generate_song(sampler, analysis, sampler.sampling)
    info = GenerationInfo(InputRecord(audio=str(music)))
    return write_generation(out, song.result, song.condition, info=info)
