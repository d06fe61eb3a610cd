"""Speed of the selection layer (docs/selection.md): batched vs per-candidate, vs sampling.

Prints one JSON line:

* ``batch_s``: ``check_batch`` + ``score_batch`` of N candidates of F frames at once (both BAS
  directions are timed apart as ``bas_s``);
* ``loop_s``: a straightforward per-candidate Python loop over ``check`` and ``score``; the two
  are timed interleaved, ``--repeats`` rounds, best of each, so both see the same machine load;
* ``speedup = loop_s / batch_s`` (target >= 10);
* ``sampling_s``: DDIM sampling of the same N candidates with the default model (untrained
  weights: the time does not depend on them), ``--steps`` steps and the default guidance;
* ``fraction_of_sampling = batch_s / sampling_s`` (target < 0.01).

The motion is smooth random motion built by the latent contract and the condition is music of
the built-in corpus run through the real front end, so every check and component does its full
work. Run: ``python benchmarks/bench_validation.py [--candidates 64 --frames 256 --steps 50]``.

``--calibrate`` instead measures every sanity check on ground truth and prints one JSON line per
source plus the thresholds the calibration rule gives (docs/selection.md): the built-in corpus
(``--tracks`` tracks at 30 fps, half as many at 24 and 60 fps), the CMU takes of
``../shared/data/mocap`` encoded at 24/30/60/120 fps and paired with the real music there, and
the beat phase of the real music against its phrase tempo.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.config import Settings, load_settings
from cc_motiongen.contract import time_derivative
from cc_motiongen.data.features import compute_features
from cc_motiongen.data.latents import quat_from_rotvec
from cc_motiongen.data.synthetic import synth_music
from cc_motiongen.device import capabilities
from cc_motiongen.types import AudioCondition, MotionDim, MotionTrajectory
from cc_motiongen.validation.beats import beat_alignment_batch
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

TEMPO = 120.0
SMOOTH_FRAMES = 6.0
SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
MARGIN = 1.5  # calibration: thresholds are the ground-truth maximum times this, two digits up
STATISTICAL = (
    "max_abs",
    "jerk_max",
    "jerk_percentile",
    "quaternion_continuity",
    "phase_rate",
    "curvature_range",
)


def smooth_motion(n: int, frames: int, fps: float, seed: int) -> np.ndarray:
    """``(N, F, 25)`` smooth random motion obeying the latent contract."""
    rng = np.random.default_rng(seed)
    smooth = lambda x, s=SMOOTH_FRAMES: gaussian_filter1d(x, s, axis=1)  # noqa: E731
    m = np.zeros((n, frames, MotionDim.CHANNELS))
    position = np.cumsum(smooth(rng.normal(0, 0.05, (n, frames, 3))), axis=1)
    m[..., MotionDim.POSITION] = position
    m[..., MotionDim.VELOCITY] = time_derivative(position, fps)
    m[..., MotionDim.ACCELERATION] = time_derivative(m[..., MotionDim.VELOCITY], fps)
    rotvec = np.cumsum(smooth(rng.normal(0, 0.02, (n, frames, 3))), axis=1)
    m[..., MotionDim.QUATERNION] = quat_from_rotvec(rotvec)
    m[..., MotionDim.ANGULAR_VELOCITY] = time_derivative(rotvec, fps)
    for channel in (MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY):
        m[..., channel] = 0.5 + smooth(rng.normal(0, 1.0, (n, frames)), 3.0)
    m[..., MotionDim.PHASE] = np.mod(np.arange(frames) / fps * TEMPO / 60.0, 1.0)
    return m


def condition_for(settings: Settings, duration: float) -> AudioCondition:
    """Built-in-corpus music of ``duration`` seconds at TEMPO, featurized for real."""
    audio = settings.audio
    y, beats = synth_music(seed=0, tempo=TEMPO, duration=duration, sr=audio.sample_rate)
    features = compute_features(y.astype(np.float32), audio)
    return AudioCondition(features.stack(), features.fps, TEMPO, beats, beats[::4])


def best_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def sampling_seconds(settings: Settings, n: int, frames: int, steps: int) -> float | None:
    """Wall time of DDIM sampling N candidates with the default model, or None if absent."""
    try:
        import torch

        from cc_motiongen.model.denoiser import build_denoiser
        from cc_motiongen.model.diffusion import GaussianDiffusion
    except ImportError:
        return None
    model = build_denoiser(settings.unet).eval()
    diffusion = GaussianDiffusion(settings.diffusion)
    audio = torch.randn(n, settings.unet.audio_channels, frames)
    generators = [torch.Generator().manual_seed(k) for k in range(n)]
    start = time.perf_counter()
    with torch.no_grad():
        diffusion.sample(
            model,
            (n, MotionDim.CHANNELS, frames),
            audio=audio,
            generators=generators,
            steps=steps,
            eta=settings.sampling.eta,
            guidance_scale=settings.sampling.guidance_scale,
            clip=None,
        )
    return time.perf_counter() - start


# ---------------------------------------------------------------- calibration on ground truth


def corpus_motion(
    settings: Settings, tracks: int
) -> Iterator[tuple[str, np.ndarray, float, float]]:
    """(source, motion, fps, tempo) of every phrase of freshly written built-in corpora."""
    from cc_motiongen.config import MotionConfig
    from cc_motiongen.data.loader import PhraseLoader
    from cc_motiongen.data.synthetic import synth_corpus

    for fps, count, seed in ((30.0, tracks, 0), (24.0, tracks // 2, 3), (60.0, tracks // 2, 2)):
        with tempfile.TemporaryDirectory() as root:
            motion = MotionConfig(fps=fps)
            synth_corpus(root, settings.audio, motion, tracks=count, seed=seed, progress=False)
            loader = PhraseLoader(root, settings.audio, settings.data, motion)
            for i in range(len(loader)):
                p = loader.load(i)
                yield f"corpus@{fps:g}", p.motion, p.motion_fps, p.tempo


def songs(settings: Settings) -> list[object]:
    from cc_motiongen.data.features import analyze_audio

    files = sorted((SHARED_DATA / "music").glob("*.ogg")) + [
        SHARED_DATA / "loops" / name for name in ("loop_garzul.flac", "loop_amen_full.flac")
    ]
    return [analyze_audio(f, settings.audio, progress=False) for f in files if f.is_file()]


def mocap_motion(
    settings: Settings, music: list[object]
) -> Iterator[tuple[str, np.ndarray, float, float]]:
    """CMU takes encoded at several frame rates, alone and paired with real music."""
    from cc_motiongen.data.mocap import encode_take, parse_bvh

    takes = [parse_bvh(p) for p in sorted((SHARED_DATA / "mocap").glob("*.bvh"))]
    for fps in (24.0, 30.0, 60.0, 120.0):
        for take in takes:
            for e in encode_take(take, fps=fps, audio=settings.audio):
                yield f"mocap@{fps:g}", e.motion, fps, e.span.tempo
    for song in music:
        for take in takes:
            for e in encode_take(take, fps=30.0, audio=settings.audio, song=song):
                yield "mocap+music@30", e.motion, 30.0, e.span.tempo


def music_phase_rate(music: list[object], fps: float = 30.0) -> float:
    """Largest relative gap between the tracked beats' rate and the phrase tempo."""
    from cc_motiongen.contract import phase_rate
    from cc_motiongen.data.latents import phase_from_beats

    worst = 0.0
    for song in music:
        for span in song.phrases:  # type: ignore[attr-defined]
            times = np.arange(int(span.duration * fps)) / fps
            if span.beat_times.size < 2 or times.size < 8:
                continue
            rate = phase_rate(phase_from_beats(times, span.beat_times), fps, 0.5)
            worst = max(worst, abs(rate / (span.tempo / 60.0) - 1.0))
    return worst


def round_up(x: float, digits: int = 2) -> float:
    """``x`` rounded up to ``digits`` significant digits."""
    if x <= 0:
        return 0.0
    scale = 10 ** (math.floor(math.log10(x)) - digits + 1)
    return math.ceil(x / scale - 1e-9) * scale


def calibrate(settings: Settings, tracks: int) -> None:
    checker = SanityChecker(settings.sanity)
    music = songs(settings)
    worst: dict[str, dict[str, float]] = {}
    failures = 0
    for source, motion, fps, tempo in [
        *corpus_motion(settings, tracks),
        *mocap_motion(settings, music),
    ]:
        values = checker.measure(motion[None], fps, tempo)
        row = worst.setdefault(source, {"phrases": 0})
        row["phrases"] += 1
        for name, v in values.items():
            if np.isfinite(v[0]):
                row[name] = max(row.get(name, 0.0), float(v[0]))
        failures += not checker.check_batch(motion[None], fps, tempo)[0].passed
    worst["music_beat_phase"] = {"phase_rate": music_phase_rate(music)}
    for source, row in worst.items():
        print(json.dumps({"source": source, **{k: float(f"{v:.4g}") for k, v in row.items()}}))
    needed = {n: max(r.get(n, 0.0) for r in worst.values()) for n in STATISTICAL}
    suggested = {n: round_up(MARGIN * v) for n, v in needed.items()}
    print(json.dumps({"ground_truth_failures": failures, "suggested": suggested}))


def time_selection(settings: Settings, n: int, frames: int, repeats: int) -> dict[str, float]:
    """Batched vs per-candidate seconds of check + score, and the batched BAS."""
    fps = settings.motion.fps
    motion = smooth_motion(n, frames, fps, seed=0)
    condition = condition_for(settings, frames / fps)
    checker, scorer = SanityChecker(settings.sanity), MusicalityScorer(settings.musicality)
    sigma = settings.musicality.bas_sigma_s

    def batched() -> None:
        checker.check_batch(motion, fps, TEMPO)
        scorer.score_batch(motion, fps, condition)

    def looped() -> None:
        for m in motion:
            traj = MotionTrajectory(m, fps)
            checker.check(traj, TEMPO)
            scorer.score(traj, condition)

    # Interleaved, best of each: on a shared machine both see the same load.
    batch_s = loop_s = np.inf
    for _ in range(repeats):
        batch_s = min(batch_s, best_time(batched, 3))
        loop_s = min(loop_s, best_time(looped, 1))
    bas_s = best_time(lambda: beat_alignment_batch(motion, fps, condition, sigma), repeats)
    passed = sum(r.passed for r in checker.check_batch(motion, fps, TEMPO))
    return {"batch_s": batch_s, "loop_s": loop_s, "bas_s": bas_s, "passed": passed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=64)
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--skip-sampling", action="store_true")
    parser.add_argument("--calibrate", action="store_true", help="measure ground truth instead")
    parser.add_argument("--tracks", type=int, default=64, help="corpus tracks for --calibrate")
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    settings = load_settings()
    if args.calibrate:
        calibrate(settings, args.tracks)
        return
    t = time_selection(settings, args.candidates, args.frames, args.repeats)
    sampling_s = None
    if not args.skip_sampling:
        sampling_s = sampling_seconds(settings, args.candidates, args.frames, args.steps)
    line = {
        "batch_s": round(t["batch_s"], 6),
        "loop_s": round(t["loop_s"], 6),
        "speedup": round(t["loop_s"] / t["batch_s"], 2),
        "sampling_s": None if sampling_s is None else round(sampling_s, 3),
        "fraction_of_sampling": None if sampling_s is None else round(t["batch_s"] / sampling_s, 6),
        "bas_s": round(t["bas_s"], 6),
        "candidates": args.candidates,
        "frames": args.frames,
        "steps": args.steps,
        "passed": t["passed"],
        "device": f"cpu ({platform.processor() or platform.machine()}), load {load_average()}",
    }
    print(json.dumps(line))


def load_average() -> float | None:
    """1-minute load average (the machine may be shared), None where unknown."""
    import os

    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


if __name__ == "__main__":
    main()
