"""Where inference time goes, and what proximal refinement buys (docs/inference.md).

Prints two JSON lines:

* ``split``: one ``SpeculativeSampler.generate`` of ``--candidates`` x ``--steps`` (default
  16 x 50) with the default model (untrained weights: the time does not depend on them) on a
  phrase of the built-in corpus, ``total_time_s`` split into ``diffusion_time_s``,
  ``validation_time_s`` and ``refinement_time_s`` with each one's fraction of the total.
  Untrained samples fail every check, so refinement runs all its steps: its worst case.
* ``refine``: the refinement study behind ``refine.enabled``'s default: ground-truth motions of
  the built-in corpus with i.i.d. Gaussian error of ``level`` x each channel's std (a stand-in
  for an imperfect denoiser), refined in the metric of the data's std (as the sampler does),
  per level: the fraction passing before refinement, after it, the
  fraction of refinements kept, the mean and worst score change (refined minus noisy, both
  scored), the largest position change, the mean seconds per refinement and which checks failed.

Run: ``python benchmarks/bench_inference.py [--candidates 16 --steps 50 --study-motions 4]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np
import torch

from cc_motiongen.config import Settings, load_settings
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.device import capabilities
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.select import Assessor
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.types import Candidate, PhraseData
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

NOISE_LEVELS = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05)


def corpus_phrases(settings: Settings, tracks: int) -> list[PhraseData]:
    root = Path(tempfile.mkdtemp(prefix="bench-inference-"))
    synth_corpus(
        root, settings.audio, settings.motion, tracks=tracks, duration=12.0, progress=False
    )
    loader = PhraseLoader(root, settings.audio, settings.data, settings.motion)
    phrases = [loader.load(i) for i in range(len(loader))]
    return [p for p in phrases if p.motion is not None and p.motion.shape[0] >= 64]


def statistics(phrases: list[PhraseData]) -> Normalizer:
    motion = np.concatenate([p.motion for p in phrases])
    audio = np.concatenate([p.audio.stack() for p in phrases])
    return Normalizer(motion.mean(0), motion.std(0) + 1e-3, audio.mean(0), audio.std(0) + 1e-3)


def time_split(settings: Settings, phrase: PhraseData, normalizer: Normalizer, args) -> dict:
    torch.manual_seed(0)
    sampler = SpeculativeSampler(
        build_denoiser(settings.unet),
        GaussianDiffusion(settings.diffusion),
        normalizer,
        fps=settings.motion.fps,
        unet=settings.unet,
        sampling=settings.sampling,
        sanity=settings.sanity,
        musicality=settings.musicality,
        refine=settings.refine.model_copy(update={"enabled": True}),
    )
    cfg = settings.sampling.model_copy(
        update={"num_candidates": args.candidates, "steps": args.steps}
    )
    warm = cfg.model_copy(update={"num_candidates": 1, "steps": 1})
    sampler.generate(phrase.to_condition(), 32, warm)  # one-off imports (torch.optim) and warm-up
    result = sampler.generate(phrase.to_condition(), args.frames, cfg)
    m = result.metrics
    parts = ("diffusion_time_s", "validation_time_s", "refinement_time_s")
    return {
        "bench": "split",
        "candidates": args.candidates,
        "steps": args.steps,
        "frames": args.frames,
        "guidance_scale": cfg.guidance_scale,
        "total_time_s": round(m.total_time_s, 4),
        **{k: round(getattr(m, k), 4) for k in parts},
        **{
            k.replace("_time_s", "_fraction"): round(getattr(m, k) / m.total_time_s, 4)
            for k in parts
        },
        "sanity_pass_rate": m.sanity_pass_rate,
    }


def refine_study(
    settings: Settings, phrases: list[PhraseData], count: int, scale: np.ndarray
) -> list[dict]:
    checker, scorer = SanityChecker(settings.sanity), MusicalityScorer(settings.musicality)
    refiner = ProximalRefiner(settings.refine, settings.sanity)
    fps = settings.motion.fps
    assessor = Assessor(
        checker,
        scorer,
        refiner,
        fps=fps,
        config=settings.refine,
        bas_sigma=settings.musicality.bas_sigma_s,
        scale=scale,
    )
    chosen = phrases[:count]
    rows = []
    for level in NOISE_LEVELS:
        stats: dict[str, list] = {key: [] for key in STUDY_KEYS}
        for k, phrase in enumerate(chosen):
            clean = phrase.motion.astype(np.float64)
            noise = np.random.default_rng(k).normal(size=clean.shape) * clean.std(0)
            noisy = (clean + level * noise).astype(np.float32)
            cond = phrase.to_condition()
            report = checker.check_batch(noisy[None], fps, cond.tempo)[0]
            score = scorer.score_batch(noisy[None], fps, cond)[0]  # scored even when failing
            drawn = Candidate(0, 0, noisy, report, score if report.passed else None)
            out = assessor.refine(drawn, cond)
            refined = scorer.score_batch(out.candidate.motion[None], fps, cond)[0].total
            stats["passed_before"].append(report.passed)
            stats["passed_after"].append(out.candidate.sanity.passed)
            stats["kept"].append(out.record.accepted)
            stats["failed"] += list(report.failed)
            stats["dscore"].append(refined - score.total)
            stats["dpos"].append(out.record.max_change["position"])
            stats["seconds"].append(out.time_s)
        rows.append(study_row(level, stats))
    return rows


STUDY_KEYS = ("passed_before", "passed_after", "kept", "failed", "dscore", "dpos", "seconds")


def study_row(level: float, stats: dict[str, list]) -> dict:
    names, counts = np.unique(stats["failed"], return_counts=True)
    return {
        "bench": "refine",
        "noise_level": level,
        "motions": len(stats["kept"]),
        "pass_before": float(np.mean(stats["passed_before"])),
        "pass_after": float(np.mean(stats["passed_after"])),
        "kept": float(np.mean(stats["kept"])),
        "mean_score_change": round(float(np.mean(stats["dscore"])), 4),
        "worst_score_change": round(float(np.min(stats["dscore"])), 4),
        "max_position_change": round(float(np.max(stats["dpos"])), 4),
        "seconds_per_refinement": round(float(np.mean(stats["seconds"])), 3),
        "failed_before": dict(zip(names.tolist(), counts.tolist(), strict=True)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--study-motions", type=int, default=4)
    parser.add_argument("--skip-split", action="store_true")
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    torch.set_num_threads(max(torch.get_num_threads(), 1))
    settings = load_settings()
    phrases = corpus_phrases(settings, tracks=3)
    normalizer = statistics(phrases)
    machine = {"machine": platform.machine(), "threads": torch.get_num_threads(), "device": "cpu"}
    if not args.skip_split:
        split = time_split(settings, phrases[0], normalizer, args)
        print(json.dumps({**split, **machine}))
    for row in refine_study(settings, phrases, args.study_motions, normalizer.motion_std):
        print(json.dumps({**row, **machine}))


if __name__ == "__main__":
    main()
