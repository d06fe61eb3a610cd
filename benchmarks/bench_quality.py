"""Quality of the bundled (or a given) model: selection vs. its controls, on two sets of music.

Prints one JSON object with sections ``held_out`` (built-in tracks synthesised with a seed the
model never saw) and ``real_music`` (the clips of ../shared/data/music, at most 30 s of each),
each with:

* ``sanity_pass_rate``: passing fraction of every candidate drawn (before refinement);
* ``selected_pass_rate``: fraction of phrases whose returned motion passes;
* ``best_of_n_musicality``: mean musicality of the returned motions (0 for a failed one);
* ``single_sample_musicality``: musicality of candidate 0 alone, unselected and unrefined;
* ``mismatched_audio_musicality``: the returned motions scored against the next phrase's audio
  (another track's, for held-out tracks);
* ``unconditional_musicality``: the same pipeline with guidance 0 (the unconditional model),
  scored against the true audio;
* ``ground_truth_musicality`` / ``ground_truth_bas_music_to_motion``: the corpus motion itself
  (null for real music, which has none);
* ``bas_music_to_motion`` / ``bas_motion_to_music``: the Beat Alignment Score of the returned
  motions, sigma and fps stated in ``bas``;
* ``diversity``: mean pairwise RMS distance between the (finite) candidates drawn for a phrase,
  in units of the model's per-channel std.

Usage: ``python benchmarks/bench_quality.py [--model DIR] [--tracks 6] [--candidates 8]
[--steps 20] [--music-seconds 30]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import Settings, load_settings
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.device import capabilities
from cc_motiongen.inference.generation import frames_for, resolve_model, sampling_with
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.song import merge_short
from cc_motiongen.types import AudioCondition
from cc_motiongen.validation.beats import beat_alignment_batch

REPO = Path(__file__).resolve().parents[1]
MUSIC = REPO / ".." / "shared" / "data" / "music"
HELD_OUT_SEED = 9001  # the bundled model's corpus uses seed 0


@dataclass
class Tally:
    """Per-phrase measurements of one section, averaged at the end."""

    drawn: int = 0
    passed: int = 0
    rows: dict[str, list[float]] = field(default_factory=dict)

    def add(self, key: str, value: float | None) -> None:
        if value is not None and np.isfinite(value):
            self.rows.setdefault(key, []).append(float(value))

    def mean(self, key: str) -> float | None:
        values = self.rows.get(key)
        return None if not values else round(float(np.mean(values)), 4)


def score_of(sampler: SpeculativeSampler, motion: np.ndarray, condition: AudioCondition) -> float:
    return sampler.scorer.score_batch(motion[None], sampler.fps, condition)[0].total


def diversity(motions: np.ndarray, scale: np.ndarray) -> float | None:
    """Mean pairwise RMS distance of ``(K, F, 25)`` motions in std units (None if K < 2)."""
    if motions.shape[0] < 2:
        return None
    z = motions / np.maximum(scale, 1e-6)
    k = z.shape[0]
    dists = [np.sqrt(np.mean((z[i] - z[j]) ** 2)) for i in range(k) for j in range(i + 1, k)]
    return float(np.mean(dists))


def evaluate_phrase(
    sampler: SpeculativeSampler,
    settings: Settings,
    condition: AudioCondition,
    other: AudioCondition,
    frames: int,
    tally: Tally,
    truth: np.ndarray | None,
) -> None:
    """Every measurement of one phrase, added to ``tally``."""
    sampling = sampling_with(settings.sampling, return_all=True)
    result = sampler.generate(condition, frames, sampling)
    cands = result.candidates
    tally.drawn += len(cands)
    tally.passed += sum(c.sanity.passed for c in cands)
    best = result.best
    tally.add("selected_pass", float(best.sanity.passed))
    tally.add("best_of_n", best.score.total if best.score and best.sanity.passed else 0.0)
    tally.add("mismatched", score_of(sampler, best.motion, other))
    first = min(cands, key=lambda c: c.index)
    tally.add("single", score_of(sampler, first.motion, condition))
    tally.add("bas_m2m", best.beat_alignment.music_to_motion if best.beat_alignment else None)
    tally.add("bas_mo2mu", best.beat_alignment.motion_to_music if best.beat_alignment else None)
    drawn = np.stack([c.motion for c in cands if np.isfinite(c.motion).all()])
    tally.add("diversity", diversity(drawn, sampler.normalizer.motion_std))
    uncond = sampler.generate(condition, frames, sampling_with(sampling, guidance_scale=0.0))
    ub = uncond.best
    tally.add("uncond", ub.score.total if ub.score and ub.sanity.passed else 0.0)
    if truth is not None:
        tally.add("gt", score_of(sampler, truth, condition))
        gt_bas = beat_alignment_batch(truth[None], sampler.fps, condition, sampler.bas_sigma)[0]
        tally.add("gt_bas", gt_bas.music_to_motion)


def summary(tally: Tally, phrases: int, with_truth: bool) -> dict[str, object]:
    return {
        "phrases": phrases,
        "sanity_pass_rate": round(tally.passed / max(tally.drawn, 1), 4),
        "selected_pass_rate": tally.mean("selected_pass"),
        "best_of_n_musicality": tally.mean("best_of_n"),
        "single_sample_musicality": tally.mean("single"),
        "mismatched_audio_musicality": tally.mean("mismatched"),
        "unconditional_musicality": tally.mean("uncond"),
        "ground_truth_musicality": tally.mean("gt") if with_truth else None,
        "bas_music_to_motion": tally.mean("bas_m2m"),
        "bas_motion_to_music": tally.mean("bas_mo2mu"),
        "ground_truth_bas_music_to_motion": tally.mean("gt_bas") if with_truth else None,
        "diversity": tally.mean("diversity"),
    }


def held_out(sampler: SpeculativeSampler, settings: Settings, tracks: int) -> dict[str, object]:
    """Built-in tracks of an unseen seed: every phrase with its ground truth."""
    with tempfile.TemporaryDirectory() as tmp:
        synth_corpus(
            tmp, settings.audio, settings.motion, tracks=tracks, seed=HELD_OUT_SEED, progress=False
        )
        loader = PhraseLoader(tmp, settings.audio, settings.data, settings.motion)
        phrases = [loader.load(i) for i in range(len(loader))]
    conditions = [p.to_condition() for p in phrases]
    tally = Tally()
    for i, phrase in enumerate(phrases):
        # the mismatched audio: a phrase of the next track
        others = [
            k
            for k in range(1, len(phrases))
            if phrases[(i + k) % len(phrases)].track_id != phrase.track_id
        ]
        j = others[0] if others else 1
        frames = frames_for(phrase.duration, sampler.fps)
        truth = (
            phrase.motion if phrase.motion is not None and len(phrase.motion) == frames else None
        )
        evaluate_phrase(
            sampler,
            settings,
            conditions[i],
            conditions[(i + j) % len(phrases)],
            frames,
            tally,
            truth,
        )
    return summary(tally, len(phrases), with_truth=True)


def real_music(
    sampler: SpeculativeSampler, settings: Settings, seconds: float
) -> dict[str, object]:
    """Phrases of the real clips (first ``seconds`` of each): no ground truth exists."""
    import soundfile as sf

    items: list[tuple[AudioCondition, int]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, path in enumerate(sorted(MUSIC.glob("*.ogg"))):
            y, sr = sf.read(path, dtype="float32", always_2d=True)
            clip = Path(tmp) / f"clip{k}.wav"
            sf.write(clip, y[: int(seconds * sr)].mean(axis=1), sr)
            analysis = analyze_audio(clip, settings.audio)
            for start, end, _ in merge_short(list(analysis.phrases), 1.0):
                items.append(
                    (song_condition(analysis, (start, end)), frames_for(end - start, sampler.fps))
                )
    tally = Tally()
    for i, (condition, frames) in enumerate(items):
        other = items[(i + len(items) // 2) % len(items)][0]
        evaluate_phrase(sampler, settings, condition, other, frames, tally, None)
    return summary(tally, len(items), with_truth=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model folder (default: bundled)")
    parser.add_argument("--tracks", type=int, default=6)
    parser.add_argument("--candidates", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--music-seconds", type=float, default=30.0)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    start = time.perf_counter()
    settings = load_settings(
        sampling={"num_candidates": args.candidates, "steps": args.steps, "max_batch": 16}
    )
    loaded = load_model(resolve_model(args.model))
    sampler = SpeculativeSampler.from_model(loaded, settings)
    report: dict[str, object] = {
        "model": str(loaded.source),
        "candidates": args.candidates,
        "steps": args.steps,
        "guidance_scale": settings.sampling.guidance_scale,
        "bas": {"sigma_s": settings.musicality.bas_sigma_s, "fps": sampler.fps},
        "held_out": held_out(sampler, settings, args.tracks),
    }
    report["real_music"] = (
        real_music(sampler, settings, args.music_seconds) if MUSIC.is_dir() else None
    )
    report["wall_s"] = round(time.perf_counter() - start, 1)
    json.dump(report, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
