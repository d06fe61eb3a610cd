"""Do songs whose phrases pass raw stitch without refinement? Built-in music at unseen seeds.

    python scripts/seam_songs.py [--model MODEL] [--songs 10] [--seconds 30] [--seed 9100]

Synthesises ``--songs`` pieces of the built-in music (``data.synthetic.synth_music``, seeds from
``--seed``, tempi spread over 90-150 bpm), generates each as a song with the model and the
default sampling settings (``inference.song.generate_song``), and prints per song: phrases, how
many had a candidate passing raw, whether the stitched song passed as stitched or needed the
song-level refinement at its seams, and which checks the stitched song failed (value,
threshold, and for a check measured per frame its worst frame and the nearest seam); then the
count of songs whose phrases all passed raw and were stitched without refinement. Settings
come from the environment as everywhere (``CCMG_SAMPLING__SEAM_BLEND_FRAMES=8``).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
import torch

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import load_settings
from cc_motiongen.data.features import analyze_signal
from cc_motiongen.data.synthetic import synth_music
from cc_motiongen.inference.generation import resolve_model
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.song import generate_song
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import SanityChecker, jerk_magnitude

FRAME_OF: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    # per-frame value of a check (its worst frame is where it fails); the others are global
    "jerk_max": lambda m, fps: jerk_magnitude(m[None], fps)[0],
    "max_abs": lambda m, fps: np.abs(m).max(axis=1),
    "quaternion_continuity": lambda m, fps: rotation_steps(m),
}


def rotation_steps(motion: np.ndarray) -> np.ndarray:
    """``(F - 1,)`` frame-to-frame rotation angle (degrees), as the checker measures it."""
    q = motion[:, MotionDim.QUATERNION]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0, 1)))


def failing_checks(
    checker: SanityChecker, motion: np.ndarray, fps: float, seams: list[int], tempo: float | None
) -> list[str]:
    """The checks ``motion (F, 25)`` fails: value against threshold, and for a check measured
    per frame its worst frame and how far that lies from the nearest seam."""
    out = []
    for check in checker.check_batch(motion[None], fps, tempo)[0].checks:
        if check.passed is not False:
            continue
        text = f"{check.name} {check.value:.3g} > {check.threshold:.3g}"
        if check.name in FRAME_OF:
            frame = int(np.argmax(FRAME_OF[check.name](motion, fps)))
            near = min(seams, key=lambda s: abs(s - frame)) if seams else None
            text += f" at frame {frame}" + ("" if near is None else f" (seam {near})")
        else:
            text += " (whole song)"
        out.append(text)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--songs", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=9100)
    args = parser.parse_args()
    torch.set_num_threads(2)
    settings = load_settings()
    loaded = load_model(resolve_model(args.model))
    sampler = SpeculativeSampler.from_model(loaded, settings)
    clean = eligible = 0
    for k in range(args.songs):
        tempo = 90.0 + 60.0 * k / max(args.songs - 1, 1)
        audio, _ = synth_music(args.seed + k, tempo, args.seconds, settings.audio.sample_rate)
        analysis = analyze_signal(audio, settings.audio, source=f"synth-{args.seed + k}")
        drawn = generate_song(sampler, analysis, settings.sampling)
        song = drawn.result
        raw = [p.result.metrics.raw_passed > 0 for p in song.phrases]
        stitched = song.refinement is None
        failed = [c.name for c in song.best.sanity.checks if c.passed is False]
        seam = ""
        if not stitched:
            kept = "kept" if song.refinement.accepted else "not kept"
            seams = [p.start_frame for p in song.phrases[1:]]
            where = failing_checks(
                sampler.checker, drawn.stitched, sampler.fps, seams, tempo=drawn.condition.tempo
            )
            seam = f"refined at its seams ({kept}; the stitched song failed {'; '.join(where)})"
        all_raw = all(raw)
        eligible += all_raw
        clean += all_raw and stitched
        print(
            f"song {k} ({tempo:.0f} bpm): {len(raw)} phrases, {sum(raw)} passed raw; "
            + ("stitched as drawn" if stitched else seam)
            + (f"; returned motion fails {failed}" if failed else "")
        )
    print(
        f"{clean} of {eligible} songs whose phrases all passed raw were stitched without refinement"
    )


if __name__ == "__main__":
    main()
