"""A whole song, as ``cc-motiongen generate --audio SONG`` runs it with the defaults.

The steps of ``commands.generation.generate_to_folder`` for an audio file, each timed: load the
bundled model (``load_s``), analyse the song (``featurize_s``), generate it phrase by phrase
(``generate_song``; its recorded metrics split that into ``sampling_s``, ``validation_s`` and
``refinement_s``, the song-level seam check and refinement included), write the folder and render
the report (``report_s``). ``other_s`` is what the parts leave of ``total_s`` (set-up, the song
loop's own bookkeeping). Prints one JSON line with ``device``, ``audio``, ``music_s``,
``total_s``, ``seconds_per_minute`` (of music), the parts, ``refinement_time_fraction``
(refinement's share of ``total_s``), ``cpu_s`` (process CPU seconds: on a shared machine the wall
time also counts the other users) and the song's quality (pass rates, score, refined phrases,
``seam_rotation_deg`` and ``seam_jerk``: the largest frame-to-frame rotation and position jerk
within 3 frames of a seam of the returned song, and the whole song's check values
``song_rotation_deg`` and ``song_jerk``).

``--schedule both`` generates the song with each ``sampling.song_schedule`` (``in_order``, then
``two_pass``; same song, settings and seeds) and prints a device line first, one line per
schedule, then ``two_pass_vs_in_order``: the ratios of their sampling and song seconds.

    python benchmarks/bench_song.py [AUDIO] [--config FILE] [--device cpu|cuda] [--precision P]
        [--steps S] [--candidates N] [--schedule two_pass|in_order|both]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from cc_motiongen.config import load_settings
from cc_motiongen.device import capabilities
from cc_motiongen.results import GenerationResult

DEFAULT_AUDIO = (
    Path(__file__).resolve().parents[1] / "../shared/data/music/Kevin_MacLeod_-_Vibe_Ace.ogg"
)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("audio", nargs="?", type=Path, default=DEFAULT_AUDIO.resolve())
    parser.add_argument("--config", type=Path, default=None, help="settings file (defaults)")
    parser.add_argument("--model", type=Path, default=None, help="model folder (bundled)")
    parser.add_argument("--device", default=None, help="overrides the settings' device")
    parser.add_argument("--precision", default=None, help="overrides sampling.precision")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--steps", type=int, default=None, help="overrides sampling.steps")
    parser.add_argument("--candidates", type=int, default=None, help="sampling.num_candidates")
    parser.add_argument("--schedule", choices=["two_pass", "in_order", "both"], default=None,
                        help="sampling.song_schedule; both: each, side by side")  # fmt: skip
    return parser.parse_args()


def settings_for(args: argparse.Namespace):
    settings = load_settings(args.config)
    if args.device is not None:
        settings = settings.model_copy(update={"device": args.device})
    named = {"precision": args.precision, "steps": args.steps, "num_candidates": args.candidates,
             "song_schedule": args.schedule}  # fmt: skip
    update = {k: v for k, v in named.items() if v is not None}
    if update:
        sampling = settings.sampling.model_copy(update=update)
        settings = settings.model_copy(update={"sampling": sampling})
    return settings


def seam_figures(result: GenerationResult) -> dict[str, float]:
    """Largest rotation step (degrees) and jerk within 3 frames of a seam, and of the song."""
    from cc_motiongen.contract import jerk_magnitude
    from cc_motiongen.types import MotionDim
    from cc_motiongen.validation.sanity import max_rotation_deg, quaternion_norms

    motion = result.best.motion[None]
    path = motion[..., MotionDim.POSITION]
    rotation, jerk = [0.0], [0.0]
    for seam in (p.start_frame for p in result.phrases[1:]):
        window = motion[:, max(seam - 4, 0) : seam + 3]  # steps and jerks touching the seam
        rotation.append(float(max_rotation_deg(window, quaternion_norms(window))[0]))
        jerk.append(float(jerk_magnitude(window[..., MotionDim.POSITION], result.fps).max()))
    song_rotation = max_rotation_deg(motion, quaternion_norms(motion))[0]
    return dict(seam_rotation_deg=round(max(rotation), 2), seam_jerk=round(max(jerk), 1),
                song_rotation_deg=round(float(song_rotation), 2),
                song_jerk=round(float(jerk_magnitude(path, result.fps).max()), 1))  # fmt: skip


def timed_song(args: argparse.Namespace) -> tuple[dict[str, float], GenerationResult, float]:
    """The generation's steps, each timed: (seconds per step, the song's result, music s)."""
    from cc_motiongen.checkpoint.exported import load_model
    from cc_motiongen.commands.report import render_report
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.device import resolve_device
    from cc_motiongen.inference.generation import resolve_model, sampling_with
    from cc_motiongen.inference.sampler import SpeculativeSampler
    from cc_motiongen.inference.song import generate_song
    from cc_motiongen.output.folder import write_generation
    from cc_motiongen.output.record import GenerationInfo, InputRecord
    from cc_motiongen.results import with_beat_confidence

    settings = settings_for(args)
    times: dict[str, float] = {}
    tick = start = time.perf_counter()
    loaded = load_model(resolve_model(args.model), device=resolve_device(settings.device))
    sampler = SpeculativeSampler.from_model(loaded, settings)
    sampling = sampling_with(settings.sampling, return_all=True)  # as generate_to_folder
    times["load_s"], tick = time.perf_counter() - tick, time.perf_counter()
    analysis = analyze_audio(args.audio, settings.audio)
    times["featurize_s"], tick = time.perf_counter() - tick, time.perf_counter()
    song = generate_song(sampler, analysis, sampling)
    result = with_beat_confidence(
        song.result, analysis.beat_confidence, settings.audio.min_beat_confidence
    )
    times["song_s"], tick = time.perf_counter() - tick, time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-song-") as out:
        write_generation(
            out, result, song.condition, info=GenerationInfo(InputRecord(audio=str(args.audio)))
        )
        render_report(out)
    times["report_s"] = time.perf_counter() - tick
    times["total_s"] = time.perf_counter() - start
    return times, result, analysis.duration


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    if args.schedule != "both":
        print(json.dumps(run_once(args)), flush=True)
        return
    device_type = torch.device(settings_device(args)).type
    print(json.dumps({"device": capabilities(device_type).describe()}), flush=True)
    lines: dict[str, dict[str, Any]] = {}
    for schedule in ("in_order", "two_pass"):
        lines[schedule] = run_once(argparse.Namespace(**{**vars(args), "schedule": schedule}))
        print(json.dumps(lines[schedule]), flush=True)
    two, one = lines["two_pass"], lines["in_order"]
    ratio = {k: round(two[k] / max(one[k], 1e-9), 3) for k in ("sampling_s", "song_s", "total_s")}
    print(json.dumps({"two_pass_vs_in_order": ratio}), flush=True)


def run_once(args: argparse.Namespace) -> dict[str, Any]:
    """One timed song: its JSON line."""
    cpu_start = time.process_time()
    times, result, music_s = timed_song(args)
    result_settings = settings_for(args)
    m = result.metrics
    parts = dict(
        featurize_s=times["featurize_s"], sampling_s=m.diffusion_time_s,
        validation_s=m.validation_time_s, refinement_s=m.refinement_time_s,
        report_s=times["report_s"], load_s=times["load_s"],
    )  # fmt: skip
    total = times["total_s"]
    device_type = torch.device(settings_device(args)).type
    line = dict(
        device=capabilities(device_type).describe(), audio=str(args.audio),
        music_s=round(music_s, 2), total_s=round(total, 2),
        seconds_per_minute=round(total / (music_s / 60.0), 2),
        **{k: round(v, 3) for k, v in parts.items()},
        other_s=round(total - sum(parts.values()), 3),
        refinement_time_fraction=round(m.refinement_time_s / total, 4),
        cpu_s=round(time.process_time() - cpu_start, 2), threads=args.threads,
        phrases=len(result.phrases), candidates=m.num_samples,
        raw_pass_rate=round(m.sanity_pass_rate, 4), song_passed=m.selected_passed,
        best_score=round(m.best_score, 4), refined_fraction=round(m.refined_fraction, 4),
        solver=result_settings.sampling.solver, steps=result_settings.sampling.steps,
        schedule=result.schedule, song_s=round(times["song_s"], 3), **seam_figures(result),
    )  # fmt: skip
    return line


def settings_device(args: argparse.Namespace) -> str:
    from cc_motiongen.device import resolve_device

    return resolve_device(settings_for(args).device)


if __name__ == "__main__":
    main()
