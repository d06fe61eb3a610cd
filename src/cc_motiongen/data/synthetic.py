"""The built-in corpus: music synthesised with NumPy and motion coupled to it.

A track is planned from its seed (:class:`MusicPlan`): tempo 80-160 bpm, optional pickup beats
before the first downbeat, phrases of ``bars_per_phrase`` bars with sections whose energy and
brightness differ (intro, verse, chorus, break), a final bar where the last chord rings out,
optional swing (late off-beat eighths) and slow tempo drift. It is rendered as kick and snare on
the beat pattern, hi-hats, a bass line and chords (:func:`render_music`), run through the same
front end as real audio (:func:`~cc_motiongen.data.features.compute_features`), given motion by
:mod:`cc_motiongen.data.synth_motion` and written in the on-disk format. The phrases are cut at
the plan's exact bar lines, so beat and bar labels are ground truth. Everything is a function of
the seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
from tqdm.auto import tqdm

from cc_motiongen.config import AudioConfig, MotionConfig
from cc_motiongen.data.features import compute_features, slice_features
from cc_motiongen.data.synth_motion import ACCENT_STYLES, synth_motion
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.types import AudioFeatures

TEMPO_RANGE = (80.0, 160.0)
SECTIONS = {  # name: (energy, brightness)
    "intro": (0.45, 0.35),
    "verse": (0.7, 0.5),
    "chorus": (1.0, 0.9),
    "break": (0.5, 0.7),
}
FORM = ("intro", "verse", "chorus", "verse", "chorus", "break", "chorus", "chorus")
MAJOR_PROGRESSIONS = ((0, 7, 9, 5), (0, 5, 7, 5), (0, 9, 5, 7))  # I-V-vi-IV, I-IV-V-IV, ...
MINOR_PROGRESSIONS = ((0, 8, 3, 10), (0, 5, 8, 7), (0, 10, 8, 7))
KEYS = ("C", "C#", "D", "D#", "E", "F", "F#", "G", "G#", "A", "A#", "B")
PEAK_LEVEL = 0.8


@dataclass(frozen=True)
class MusicPlan:
    """Everything a track's music depends on; drawn from the seed by :func:`plan_music`."""

    seed: int
    tempo: float
    pickup_beats: int  # beats before the first downbeat
    offset_s: float  # silence before the first beat
    phrases: int  # full phrases of bars_per_phrase bars
    bars_per_phrase: int
    beats_per_bar: int
    sections: tuple[str, ...]  # one per full phrase
    swing: float  # delay of off-beat eighths, fraction of an eighth
    drift: float  # relative amplitude of the slow tempo drift
    key: int  # pitch class of the tonic
    minor: bool
    progression: tuple[int, ...]  # semitones above the tonic, one chord per bar

    @property
    def total_beats(self) -> int:
        """Pickup, full phrases and the final ringing bar."""
        return self.pickup_beats + (self.phrases * self.bars_per_phrase + 1) * self.beats_per_bar


def plan_music(
    seed: int,
    tempo: float | None = None,
    duration: float = 30.0,
    bars_per_phrase: int = 4,
    beats_per_bar: int = 4,
    *,
    pickup: int | None = None,
    cover: bool = False,
) -> MusicPlan:
    """Draw a plan; full phrases fill ``duration`` (at least two, plus pickup and final bar).

    ``cover`` makes the music at least ``duration`` long; ``pickup`` fixes the pickup beats.
    """
    rng = np.random.default_rng(seed)
    tempo = float(rng.uniform(*TEMPO_RANGE)) if tempo is None else float(tempo)
    phrase_s = bars_per_phrase * beats_per_bar * 60.0 / tempo
    fill = (duration - beats_per_bar * 60.0 / tempo) / phrase_s
    phrases = max(2, int(np.ceil(fill)) if cover else round(fill))
    start = int(rng.integers(0, 2))
    drawn_pickup = int(rng.choice([0, 2, 3]))  # drawn even when fixed: the rest stays the same
    minor = bool(rng.random() < 0.4)
    progressions = MINOR_PROGRESSIONS if minor else MAJOR_PROGRESSIONS
    return MusicPlan(
        seed=seed,
        tempo=tempo,
        pickup_beats=drawn_pickup if pickup is None else pickup,
        offset_s=float(rng.uniform(0.05, 0.3)),
        phrases=phrases,
        bars_per_phrase=bars_per_phrase,
        beats_per_bar=beats_per_bar,
        sections=tuple(FORM[(start + k) % len(FORM)] for k in range(phrases)),
        swing=float(rng.uniform(0.15, 0.33)) if rng.random() < 0.3 else 0.0,
        drift=float(rng.uniform(0.005, 0.015)) if rng.random() < 0.3 else 0.0,
        key=int(rng.integers(0, 12)),
        minor=minor,
        progression=progressions[int(rng.integers(0, len(progressions)))],
    )


def beat_times_of(plan: MusicPlan) -> np.ndarray:
    """All beats (seconds): the plan's tempo with a slow sinusoidal drift, integrated exactly."""
    rng = np.random.default_rng([plan.seed, 1])
    period = 60.0 / plan.tempo
    cycle = rng.uniform(8.0, 16.0) * period * plan.beats_per_bar / 4.0
    k = np.arange(plan.total_beats + 1)
    # beat k sits at the integral of the drifting period: k*T + drift*T*sin(...)-term
    wobble = (
        plan.drift
        * period
        * (cycle / (2 * np.pi * period))
        * np.sin(2 * np.pi * k * period / cycle + rng.uniform(0, 2 * np.pi))
    )
    return plan.offset_s + k * period + wobble - wobble[0]


# ---------------------------------------------------------------- instruments


def _envelope(n: int, sr: int, decay_s: float, attack_s: float = 0.001) -> np.ndarray:
    t = np.arange(n) / sr
    return np.minimum(t / attack_s, 1.0) * np.exp(-t / decay_s)


def kick(sr: int) -> np.ndarray:
    n = int(0.3 * sr)
    t = np.arange(n) / sr
    freq = 45.0 + 110.0 * np.exp(-t / 0.03)
    return np.sin(2 * np.pi * np.cumsum(freq) / sr) * _envelope(n, sr, 0.12)


def snare(sr: int, rng: np.random.Generator) -> np.ndarray:
    n = int(0.25 * sr)
    t = np.arange(n) / sr
    noise = np.diff(rng.standard_normal(n + 1))
    return 0.5 * noise * _envelope(n, sr, 0.05) + 0.6 * np.sin(2 * np.pi * 190 * t) * _envelope(
        n, sr, 0.04
    )


def hat(sr: int, rng: np.random.Generator, decay_s: float = 0.012) -> np.ndarray:
    n = int(max(0.06, 6 * decay_s) * sr)
    return 0.3 * np.diff(rng.standard_normal(n + 2), 2) * _envelope(n, sr, decay_s)


WAVETABLE_SIZE = 4096


def tone(freq: float, n: int, sr: int, harmonics: int, decay_s: float) -> np.ndarray:
    """A plucked/held note: ``harmonics`` partials with 1/k amplitudes, soft attack."""
    cycle = np.arange(WAVETABLE_SIZE) / WAVETABLE_SIZE
    partials = np.arange(1, harmonics + 1)[:, None]
    table = (np.sin(2 * np.pi * partials * cycle) / partials).sum(axis=0)
    index = (np.arange(n) * (freq * WAVETABLE_SIZE / sr)).astype(np.int64) % WAVETABLE_SIZE
    return table[index] * _envelope(n, sr, decay_s, attack_s=0.01)


def place(out: np.ndarray, shot: np.ndarray, times: np.ndarray, sr: int, gains) -> None:
    """Add ``shot`` at each time (seconds) with its gain."""
    for time, gain in zip(times, np.broadcast_to(gains, np.shape(times)), strict=True):
        i = round(time * sr)
        if 0 <= i < out.size:
            seg = shot[: out.size - i]
            out[i : i + seg.size] += gain * seg


def midi_hz(note: float) -> float:
    return 440.0 * 2.0 ** ((note - 69) / 12.0)


# ---------------------------------------------------------------- the arrangement


def bar_sections(plan: MusicPlan) -> list[tuple[float, float]]:
    """(energy, brightness) of every bar from the first downbeat, final bar included."""
    per_phrase = [SECTIONS[name] for name in plan.sections]
    bars = [
        per_phrase[b // plan.bars_per_phrase] for b in range(plan.phrases * plan.bars_per_phrase)
    ]
    return [*bars, bars[-1]]


def render_drums(plan: MusicPlan, beats: np.ndarray, out: np.ndarray, sr: int) -> None:
    rng = np.random.default_rng([plan.seed, 2])
    bpb, pick = plan.beats_per_bar, plan.pickup_beats
    sections = bar_sections(plan)
    k_shot, s_shot, h_shot, o_shot = kick(sr), snare(sr, rng), hat(sr, rng), hat(sr, rng, 0.08)
    for k in range(beats.size - 1 - bpb):  # no drums in the final ringing bar
        bar, pos = divmod(k - pick, bpb)
        energy, _ = sections[max(bar, 0)]
        period = beats[k + 1] - beats[k]
        if k < pick:  # pickup: hats only, building in
            place(out, h_shot, beats[k : k + 1], sr, 0.6)
            continue
        if pos % 2 == 0:
            place(out, k_shot, beats[k : k + 1], sr, (1.0 if pos == 0 else 0.75) * energy)
        if pos % 2 == 1 and energy > 0.5:
            place(out, s_shot, beats[k : k + 1], sr, 0.8 * energy)
        off = beats[k] + period * 0.5 * (1.0 + plan.swing)
        place(out, h_shot, np.array([beats[k]]), sr, 0.7 * energy)
        place(out, o_shot if energy > 0.9 else h_shot, np.array([off]), sr, 0.35 * energy)
    final = beats[pick + plan.phrases * plan.bars_per_phrase * bpb]
    place(out, k_shot, np.array([final]), sr, 1.0)
    place(out, hat(sr, rng, 0.6), np.array([final]), sr, 0.8)  # crash on the last downbeat


def render_harmony(plan: MusicPlan, beats: np.ndarray, out: np.ndarray, sr: int) -> None:
    """Bass on the root (beats 1 and 3, eighth pickups) and a chord per bar."""
    bpb, pick = plan.beats_per_bar, plan.pickup_beats
    third = 3 if plan.minor else 4
    for bar, (energy, bright) in enumerate(bar_sections(plan)):
        start = beats[pick + bar * bpb]
        end = beats[min(pick + (bar + 1) * bpb, beats.size - 1)]
        root = 36 + plan.key + plan.progression[bar % len(plan.progression)] % 12
        last = bar == len(bar_sections(plan)) - 1
        n = int((end - start) * sr * (2.0 if last else 1.02))
        harmonics = 2 + round(6 * bright)
        notes = [tone(midi_hz(root + 24 + iv), n, sr, harmonics, 1.5) for iv in (0, third, 7)]
        chord = np.sum(notes, axis=0)
        place(out, chord, np.array([start]), sr, 0.12 * energy)
        for pos in range(0, bpb, 2):
            k = pick + bar * bpb + pos
            if k < beats.size - 1 and not (last and pos > 0):
                length = int((beats[k + 1] - beats[k]) * sr * 1.8)
                place(
                    out,
                    tone(midi_hz(root), length, sr, 3, 0.25),
                    beats[k : k + 1],
                    sr,
                    0.5 * energy,
                )


def render_music(plan: MusicPlan, sr: int) -> tuple[np.ndarray, np.ndarray]:
    """Audio (float32, peak ``PEAK_LEVEL``) and beat times (seconds) of a plan.

    The audio ends one bar after the last full phrase (the final chord rings out).
    """
    beats = beat_times_of(plan)
    out = np.zeros(int(np.ceil(beats[-1] * sr)))
    render_drums(plan, beats, out, sr)
    render_harmony(plan, beats, out, sr)
    fade = min(out.size, int(0.05 * sr))
    out[-fade:] *= np.linspace(1.0, 0.0, fade)
    out *= PEAK_LEVEL / max(float(np.abs(out).max()), 1e-9)
    return out.astype(np.float32), beats[:-1]


def synth_music(seed: int, tempo: float, duration: float, sr: int) -> tuple[np.ndarray, np.ndarray]:
    """Music of exactly ``duration`` seconds at ``tempo`` bpm and its beat times (seconds).

    The first beat is a downbeat, so ``beats[::4]`` are the bar lines.
    """
    plan = plan_music(seed, tempo, duration, pickup=0, cover=True)
    audio, beats = render_music(plan, sr)
    n = round(duration * sr)
    audio = np.pad(audio, (0, max(0, n - audio.size)))[:n]
    return audio, beats[beats < duration]


# ---------------------------------------------------------------- the corpus


def phrase_edges(
    plan: MusicPlan, beats: np.ndarray, end: float, min_phrase_s: float
) -> list[tuple[float, float, int, str]]:
    """(start, end, num_bars, section) of every phrase: pickup, full phrases, final bar."""
    bpb, pick = plan.beats_per_bar, plan.pickup_beats
    downbeat = beats[pick]
    bars_in = plan.bars_per_phrase * bpb
    lead_in = downbeat >= min_phrase_s  # else the silence before it joins the first phrase
    spans = [(0.0, float(downbeat), 0, "pickup")] if lead_in else []
    for p in range(plan.phrases):
        start = float(beats[pick + p * bars_in]) if p or lead_in else 0.0
        stop = float(beats[pick + (p + 1) * bars_in])
        spans.append((start, stop, plan.bars_per_phrase, plan.sections[p]))
    spans.append((spans[-1][1], end, 1, "outro"))
    return spans


def phrase_records(
    plan: MusicPlan,
    beats: np.ndarray,
    spans: list[tuple[float, float, int, str]],
    features: AudioFeatures,
    latents: list[np.ndarray],
) -> list[PhraseRecord]:
    """One record per phrase: its audio slice, latent and beats (seconds from its start)."""
    records = []
    for k, ((start, end, bars, section), latent) in enumerate(zip(spans, latents, strict=True)):
        inside = beats[(beats >= start - 1e-9) & (beats < end - 1e-9)] - start
        records.append(
            PhraseRecord(
                phrase_id=f"p{k:03d}",
                start_time=start,
                end_time=end,
                num_bars=bars,
                audio=slice_features(features, start, end),
                motion=latent,
                beat_times=np.clip(inside, 0.0, end - start),
                tempo=plan.tempo,
                section=section,
            )
        )
    return records


def synth_track(
    root: str | Path,
    track_id: str,
    seed: int,
    audio: AudioConfig,
    motion: MotionConfig,
    *,
    duration: float = 30.0,
    write_wav: bool = False,
) -> Path:
    """Synthesise, featurise and write one track of the corpus; return its folder."""
    plan = plan_music(seed, None, duration, audio.bars_per_phrase, audio.beats_per_bar)
    music, beats = render_music(plan, audio.sample_rate)
    features = compute_features(music, audio)
    spans = phrase_edges(plan, beats, music.size / audio.sample_rate, audio.min_phrase_s)
    style = ACCENT_STYLES[seed % len(ACCENT_STYLES)]
    latents = synth_motion(
        seed,
        features,
        beats,
        [(s[0], s[1]) for s in spans],
        plan.beats_per_bar,
        pick=plan.pickup_beats,
        fps=motion.fps,
        style=style,
    )
    records = phrase_records(plan, beats, spans, features, latents)
    folder = write_track(
        root,
        track_id,
        records,
        tempo=plan.tempo,
        audio_fps=audio.fps,
        motion_fps=motion.fps,
        style=style,
        key=KEYS[plan.key],
        mode="minor" if plan.minor else "major",
    )
    if write_wav:
        sf.write(folder / f"{track_id}.wav", music, audio.sample_rate, subtype="PCM_16")
    return folder


def synth_corpus(
    root: str | Path,
    audio: AudioConfig,
    motion: MotionConfig,
    *,
    tracks: int = 64,
    seed: int = 0,
    duration: float = 30.0,
    write_wav: bool = False,
    progress: bool = True,
) -> list[Path]:
    """Write ``tracks`` tracks (``synth-0000`` ...); track k uses seed ``seed * 100003 + k``."""
    folders = []
    for k in tqdm(range(tracks), desc="synth-data", disable=not progress):
        folders.append(
            synth_track(
                root,
                f"synth-{k:04d}",
                seed * 100003 + k,
                audio,
                motion,
                duration=duration,
                write_wav=write_wav,
            )
        )
    return folders
