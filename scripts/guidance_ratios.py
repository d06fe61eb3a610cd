"""The returned motion's median ratios to ground truth under guidance settings, on a corpus.

    PYTHONPATH=src python scripts/guidance_ratios.py CORPUS [--model PATH] [--phrases 32]
        [--candidates 8] [--steps 20] [--guidance 2.5 1.0 ...] [--style 1.0 ...]

CORPUS is a phrase folder (``cc-motiongen synth-data --out CORPUS --tracks 6 --seed 7777``
makes a validation corpus of the built-in dancer that no training or ``evaluate`` set uses).
Every phrase is drawn once per setting (``--guidance`` path scales, each with every ``--style``
scale; without ``--style``, the style channels take the path's scale) and the selected motion
is compared with the phrase's own motion by ``evaluation.ratios.median_ratios``: root speed,
turn rate and the style channels' medians. Prints one JSON row per setting with the raw pass
rate and the machine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.device import cpu_name
from cc_motiongen.evaluation.ratios import median_ratios
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.inference.sampler import SpeculativeSampler

KEYS = (
    "root_speed_ratio",
    "turn_rate_ratio",
    "channel_median_ratio.tension",
    "channel_median_ratio.momentum",
    "channel_median_ratio.stability",
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("corpus", type=Path)
    parser.add_argument("--model", type=Path, default=BUNDLED_MODEL)
    parser.add_argument("--phrases", type=int, default=32)
    parser.add_argument("--candidates", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--guidance", type=float, nargs="+", default=[2.5])
    parser.add_argument("--style", type=float, nargs="*", default=None)
    args = parser.parse_args()

    loaded = load_model(args.model)
    sampler = SpeculativeSampler.from_model(loaded)
    s = loaded.settings
    loader = PhraseLoader(str(args.corpus), s.audio, s.data, s.motion)
    count = min(args.phrases, len(loader.refs))
    stride = max(1, len(loader.refs) // count)
    phrases = [loader.load(i * stride) for i in range(count)]
    print(json.dumps({"machine": cpu_name(), "phrases": count}))
    for path in args.guidance:
        for style in args.style if args.style else [path]:
            cfg = sampler.sampling.model_copy(
                update={
                    "num_candidates": args.candidates,
                    "steps": args.steps,
                    "guidance_scale": path,
                    "style_guidance_scale": style,
                }
            )
            start, returned, truth, passes = time.perf_counter(), [], [], []
            for ph in phrases:
                result = sampler.generate(ph.to_condition(), ph.motion.shape[0], cfg)
                returned.append([result.best.motion])
                truth.append(ph.motion)
                passes.append(result.metrics.sanity_pass_rate)
            ratios = median_ratios(returned, truth, sampler.fps, 0, True)
            row = {"guidance": path, "style_guidance": style, "raw_pass": float(np.mean(passes))}
            row |= {k: round(ratios[k].value, 3) for k in KEYS}
            print(json.dumps(row | {"s": round(time.perf_counter() - start, 1)}), flush=True)


if __name__ == "__main__":
    main()
