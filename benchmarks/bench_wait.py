"""The wait: wall time from ``generate`` to the report, the BVH and the MP4, split into parts.

For each length (``--seconds``, default 20 60 180) a recording is synthesised (the built-in
corpus's music, ``data.synthetic.synth_music``: an input outside ``../shared/data``) and written
as a 22 050 Hz WAV. Then, per mode (``--modes``, default both) and per source tree (this one, and
``--baseline SRC`` when given, e.g. ``/work/main/src``; the baseline first), one fresh process
runs what a user runs:

* ``alone``: ``cc-motiongen generate --audio SONG --out OUT`` (the folder and its report);
* ``views``, the report, the BVH and the MP4: ``together``, ``generate ... --bvh --mp4`` in one
  process, when the tree has those options, else ``separate``: ``generate``, then
  ``export OUT --bvh`` and ``render OUT --mp4`` as two more processes.

Inside the generate process (typer's app called once, as ``cc-motiongen`` calls it) each part's
wall time is taken by wrapping the package function that does it (nothing of the package is
changed): the interpreter's start-up (from the parent's spawn to the profiler's first line),
imports (``cc_motiongen.cli``), model load (torch included), audio decoding, features, tempo and
beats, sampling / validation / refinement (the record's own timers), the song loop around them
(stitching, projection, history), writing the folder, the report PNG, the player's decoding, its
audio, its page, the BVH, the MP4, the exit (from the last line printed to the process's end:
the interpreter's teardown) and ``other`` (everything not listed); with ``--mp4`` the MP4 is
encoded while the report is drawn, and ``overlap`` (negative) is the time counted twice, so that
the parts add up to the wall time. The imports are ``start-up imports``
(``cc_motiongen.cli``, what every command pays) and ``later imports`` (the modules of the parts
above, torch among them, imported up front here so that no part is charged with them;
``separate`` counts the render modules in its generate process too, about 0.1 s). The
``export`` and ``render`` processes of ``separate`` are parts of their own.

Prints one JSON line per (length, mode, tree): ``wall_s``, ``sampling_s`` (diffusion), the parts
in seconds and ``shares`` (fraction of ``wall_s``), then, with ``--baseline``, one line per
(length, mode) with the ratios baseline / this tree (the wall, the wall less sampling, each
part). Run:
``PYTHONPATH=src python benchmarks/bench_wait.py --baseline /work/main/src [--seconds 20 60 180]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# (part, module, attribute): the function whose calls make up that part of the wall time. A
# function is wrapped where the caller looks it up: in this tree the command layer imports it
# from its own module when it runs; in a tree from before the command layer (``--baseline``)
# the caller bound it at import (``report.render``, ``inference.generation``). A module or an
# attribute a tree lacks is skipped, so each call is counted once in either tree.
PARTS = (
    ("model load", "cc_motiongen.inference.generation", "load_generation_model"),
    ("audio decoding", "cc_motiongen.data.features", "load_audio"),
    ("features", "cc_motiongen.data.features", "compute_features"),
    ("tempo and beats", "cc_motiongen.data.features", "track_beats"),
    ("song loop", "cc_motiongen.inference.song", "generate_song"),
    ("writing", "cc_motiongen.inference.generation", "write_generation"),  # before
    ("writing", "cc_motiongen.output.folder", "write_generation"),
    ("report png", "cc_motiongen.report.render", "render_png"),  # before
    ("report png", "cc_motiongen.report.figure", "render_png"),
    ("decoding", "cc_motiongen.render.decode", "decode_motion"),  # whoever calls it
    ("player audio", "cc_motiongen.report.player", "ogg_audio"),
    ("player page", "cc_motiongen.report.render", "player_html"),  # before
    ("player page", "cc_motiongen.report.render", "render_html"),  # before
    ("player page", "cc_motiongen.report.player", "player_html"),
    ("player page", "cc_motiongen.report.page", "render_html"),
    ("bvh", "cc_motiongen.render.bvh_out", "write_bvh"),
    ("mp4", "cc_motiongen.render.video", "write_mp4"),
    ("(views)", "cc_motiongen.inference.generation", "see_the_dance"),  # before
    ("(views)", "cc_motiongen.commands.generation", "see_the_dance"),  # holds the six above
)
INSIDE_VIEWS = ("bvh", "mp4", "report png", "player audio", "player page")
SAMPLER_PARTS = {  # the record's own timers, inside "song loop"
    "sampling": "diffusion_time_s",
    "validation": "validation_time_s",
    "refinement": "refinement_time_s",
}
SONG_TEMPO, SONG_SEED = 117.0, 7


def timed(name: str, fn: Callable[..., Any], spent: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - start

    return wrapper


def child(song: str, out: str, views: bool, spawned: float, candidates: str) -> None:
    """One ``generate`` process, profiled; prints its parts as one JSON object, then the
    clock time at which it is done (the parent counts the rest as the exit)."""
    import importlib

    spent: dict[str, float] = {"interpreter start-up": time.time() - spawned}
    start = time.perf_counter()
    from cc_motiongen.cli import app

    spent["start-up imports"] = time.perf_counter() - start
    for name, module, attribute in PARTS:  # modules generate imports anyway (torch included)
        try:
            target = importlib.import_module(module)
        except ModuleNotFoundError:  # a module of the other tree
            continue
        if hasattr(target, attribute):
            setattr(target, attribute, timed(name, getattr(target, attribute), spent))
    spent["later imports"] = time.perf_counter() - start - spent["start-up imports"]
    args = ["generate", "--audio", song, "--out", out] + (["--bvh", "--mp4"] if views else [])
    args += ["--candidates", candidates] if candidates != "default" else []
    try:
        app(args, standalone_mode=False)
    finally:
        spent["in-process"] = time.perf_counter() - start
    print(json.dumps(spent))
    print(json.dumps({"done_at": time.time()}), flush=True)
    try:  # then end as the console entry (cli.main) of the tree ends
        from cc_motiongen.quick_exit import leave
    except ImportError:  # a tree before it: the interpreter's teardown
        return
    leave(0)


def run(cmd: list[str], src: str) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": src, "PYTHONWARNINGS": "ignore"}
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if done.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return wall, done.stdout


def supports_together(src: str) -> bool:
    package = Path(src) / "cc_motiongen"
    options = [package / "commands" / "options.py", package / "cli_options.py"]  # now, before
    return any(p.is_file() and "--mp4" in p.read_text(encoding="utf-8") for p in options)


def profile(
    song: Path, work: Path, src: str, seconds: float, tree: str, mode: str, candidates: str
) -> dict[str, Any]:
    """The parts of one user's wait with the tree ``src``: ``alone`` (``generate``, the report
    only) or the report, BVH and MP4 (``together`` where the tree has ``--bvh``/``--mp4``, else
    ``separate``)."""
    out = work / f"{tree}-{mode}-{int(seconds)}"
    together = mode != "alone" and supports_together(src)
    if mode != "alone":
        mode = "together" if together else "separate"
    me = [sys.executable, __file__, "--child", str(song), str(out), str(int(together))]
    wall, stdout = run([*me, repr(time.time()), candidates], src)
    ended = time.time()
    lines = stdout.strip().splitlines()
    spent = json.loads(lines[-2])
    spent["exit"] = ended - json.loads(lines[-1])["done_at"]
    parts = {k: v for k, v in spent.items() if k not in ("in-process", "song loop", "(views)")}
    if "(views)" in spent:  # the MP4 is encoded while the report is drawn: count that once
        inside = sum(spent.get(k, 0.0) for k in INSIDE_VIEWS)
        parts["overlap (mp4 with the report)"] = -max(0.0, inside - spent["(views)"])
    metrics = json.loads((out / "result.json").read_text())["metrics"]
    sampler = {part: float(metrics[key]) for part, key in SAMPLER_PARTS.items()}
    parts.update(sampler)
    parts["song loop"] = spent.get("song loop", 0.0) - sum(sampler.values())
    if mode == "separate":
        cli = [sys.executable, "-m", "cc_motiongen"]
        parts["export command"], _ = run(
            [*cli, "export", str(out), "--bvh", str(out / "d.bvh")], src
        )
        parts["render command"], _ = run(
            [*cli, "render", str(out), "--mp4", str(out / "d.mp4")], src
        )
        wall += parts["export command"] + parts["render command"]
    parts["other"] = wall - sum(parts.values())
    return {
        "bench": "wait",
        "tree": tree,
        "src": src,
        "seconds": seconds,
        "mode": mode,
        "candidates": candidates,
        "wall_s": round(wall, 3),
        "sampling_s": round(sampler["sampling"], 3),
        "wall_minus_sampling_s": round(wall - sampler["sampling"], 3),
        "x_music": round(wall / seconds, 4),
        "s_per_minute": round(60.0 * wall / seconds, 2),
        "parts_s": {k: round(v, 3) for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
        "shares": {k: round(v / wall, 4) for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
    }


def song_file(work: Path, seconds: float) -> Path:
    import soundfile as sf

    from cc_motiongen.data.synthetic import synth_music

    path = work / f"song{int(seconds)}.wav"
    y, _ = synth_music(SONG_SEED, SONG_TEMPO, float(seconds), 22050)
    sf.write(path, y, 22050)
    return path


def main() -> None:
    if sys.argv[1:2] == ["--child"]:
        song, out, together, spawned, candidates = sys.argv[2:7]
        child(song, out, together == "1", float(spawned), candidates)
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, nargs="+", default=[20.0, 60.0, 180.0])
    parser.add_argument("--baseline", help="another tree's src/ to compare with, side by side")
    parser.add_argument(
        "--modes",
        nargs="+",
        choices=("alone", "views"),
        default=["alone", "views"],
        help="alone: generate (the report); views: also the BVH and the MP4",
    )
    parser.add_argument(
        "--candidates",
        default="default",
        help="generate's --candidates (default: its own, 16); fewer shortens only the sampling",
    )
    args = parser.parse_args()
    here = str(Path(__file__).resolve().parents[1] / "src")
    trees = [("this", here)] + ([("baseline", args.baseline)] if args.baseline else [])
    print(json.dumps({"bench": "wait", "load_average": os.getloadavg(), "cpus": os.cpu_count()}))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for seconds in args.seconds:
            song = song_file(work, seconds)
            for mode in args.modes:
                lines = {}
                for tree, src in trees[::-1]:  # the baseline first: a cold page cache is its burden
                    lines[tree] = profile(song, work, src, seconds, tree, mode, args.candidates)
                    print(json.dumps(lines[tree]), flush=True)
                if "baseline" in lines:
                    print(json.dumps(ratios(lines["baseline"], lines["this"])), flush=True)


def ratios(base: dict[str, Any], this: dict[str, Any]) -> dict[str, Any]:
    """Baseline over this tree: the wall, the wall less sampling, and each part's seconds."""
    parts = {}
    for name, value in this["parts_s"].items():
        if name in base["parts_s"] and value > 0 and base["parts_s"][name] > 0:
            parts[name] = round(base["parts_s"][name] / value, 3)
    return {
        "bench": "wait",
        "seconds": this["seconds"],
        "mode": this["mode"],
        "wall_baseline_over_this": round(base["wall_s"] / this["wall_s"], 3),
        "non_sampling_baseline_over_this": round(
            base["wall_minus_sampling_s"] / this["wall_minus_sampling_s"], 3
        ),
        "parts_baseline_over_this": parts,
        "load_average": os.getloadavg(),
    }


if __name__ == "__main__":
    main()
