"""The wait: wall time from ``generate`` to the report, the BVH and the MP4, split into parts.

For each length (``--seconds``, default 20 60 180) a recording is synthesised (the built-in
corpus's music, ``data.synthetic.synth_music``: an input outside ``../shared/data``) and written
as a 22 050 Hz WAV. Then, per source tree (this one, and ``--baseline SRC`` when given, e.g.
``/work/main/src``), one fresh process runs what a user runs:

* ``together``: ``cc-motiongen generate --audio SONG --out OUT --bvh --mp4``, in-process (typer's
  app called once), when the tree has those options;
* ``separate``: ``generate``, then ``export OUT --bvh`` and ``render OUT --mp4`` as two more
  processes (what a user of a tree without ``--bvh``/``--mp4`` runs).

Inside the generate process each part's wall time is taken by wrapping the package function that
does it (nothing of the package is changed): imports (``cc_motiongen.cli``), model load (torch
included), audio decoding, features, tempo and beats, sampling / validation / refinement (the
record's own timers), the song loop around them (stitching, projection, history), writing the
folder, the report PNG, the player's decoding, its audio, its page, the BVH, the MP4, and
``other`` (interpreter start-up and everything not listed); with ``--mp4`` the MP4 is encoded
while the report is drawn, and ``overlap`` (negative) is the time counted twice, so that the
parts add up to the wall time. The imports are ``start-up
imports`` (``cc_motiongen.cli``, what every command pays) and ``later imports`` (the modules of
the parts above, torch among them, imported up front here so that no part is charged with
them; ``separate`` counts the render modules in its generate process too, about 0.1 s). The
``export`` and ``render`` processes of ``separate`` are parts of their own.

Prints one JSON line per (length, tree): ``wall_s``, ``sampling_s`` (diffusion), the parts in
seconds and ``shares`` (fraction of ``wall_s``), then one line per length with the ratios
baseline / this tree. Run:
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


def child(song: str, out: str, together: bool) -> None:
    """One ``generate`` process, profiled; prints its parts as one JSON object."""
    import importlib

    spent: dict[str, float] = {}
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
    args = ["generate", "--audio", song, "--out", out] + (["--bvh", "--mp4"] if together else [])
    try:
        app(args, standalone_mode=False)
    finally:
        spent["in-process"] = time.perf_counter() - start
    print(json.dumps(spent))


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


def profile(song: Path, work: Path, src: str, seconds: float, tree: str) -> dict[str, Any]:
    """The parts of one user's wait with the tree ``src``."""
    out = work / f"{tree}-{int(seconds)}"
    together = supports_together(src)
    me = [sys.executable, __file__, "--child", str(song), str(out), str(int(together))]
    wall, stdout = run(me, src)
    spent = json.loads(stdout.strip().splitlines()[-1])
    parts = {k: v for k, v in spent.items() if k not in ("in-process", "song loop", "(views)")}
    if "(views)" in spent:  # the MP4 is encoded while the report is drawn: count that once
        inside = sum(spent.get(k, 0.0) for k in INSIDE_VIEWS)
        parts["overlap (mp4 with the report)"] = -max(0.0, inside - spent["(views)"])
    metrics = json.loads((out / "result.json").read_text())["metrics"]
    sampler = {part: float(metrics[key]) for part, key in SAMPLER_PARTS.items()}
    parts.update(sampler)
    parts["song loop"] = spent.get("song loop", 0.0) - sum(sampler.values())
    if not together:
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
        "mode": "together" if together else "separate",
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
        song, out, together = sys.argv[2:5]
        child(song, out, together == "1")
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, nargs="+", default=[20.0, 60.0, 180.0])
    parser.add_argument("--baseline", help="another tree's src/ to compare with, side by side")
    args = parser.parse_args()
    here = str(Path(__file__).resolve().parents[1] / "src")
    trees = [("this", here)] + ([("baseline", args.baseline)] if args.baseline else [])
    print(json.dumps({"bench": "wait", "load_average": os.getloadavg(), "cpus": os.cpu_count()}))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for seconds in args.seconds:
            song = song_file(work, seconds)
            lines = {}
            for tree, src in trees[::-1]:  # the baseline first: a cold page cache is its burden
                lines[tree] = profile(song, work, src, seconds, tree)
                print(json.dumps(lines[tree]), flush=True)
            if "baseline" in lines:
                base, this = lines["baseline"], lines["this"]
                print(json.dumps({
                    "bench": "wait", "seconds": seconds,
                    "wall_baseline_over_this": round(base["wall_s"] / this["wall_s"], 3),
                    "non_sampling_baseline_over_this": round(
                        base["wall_minus_sampling_s"] / this["wall_minus_sampling_s"], 3),
                    "load_average": os.getloadavg(),
                }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
