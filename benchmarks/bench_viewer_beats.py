"""Is the exported dance on the beat as a viewer sees it? Measured from the BVH alone.

    PYTHONPATH=src python benchmarks/bench_viewer_beats.py [--model PATH] [--songs 7]
        [--duration 24] [--extra-audio FILE ...] [--settings off on] [--work DIR]
        [--candidates N] [--steps N] [--seed 0]

Songs: the built-in synthesiser's music (``synth_music``) at seeds 700, 701, ... with tempos
spread evenly over 85-150 bpm, written as WAV files, plus any ``--extra-audio`` recordings.
For each setting of ``sampling.beat_phase`` (``CCMG_SAMPLING__BEAT_PHASE``), every song goes
through ``cc-motiongen generate --audio SONG --bvh`` in a subprocess with the same seed, and the
exported BVH is scored by a measurement that shares no code with the project's beat code:

- the BVH is read by ``bvhio`` (world joint positions of every joint but the end sites) and
  resampled to 60 fps (linear interpolation in time);
- kinematic beats are the local minima of the mean joint speed smoothed by a Gaussian of
  sigma 5 frames at 60 fps (Li et al., "AI Choreographer", ICCV 2021; Siyao et al.,
  "Bailando", CVPR 2022);
- music beats are ``librosa.beat.beat_track`` of the song file;
- BAS is Bailando's Beat Align Score: the mean over music beats of exp(-d^2 / (2 sigma^2)),
  sigma 0.05 s, d the distance to the nearest kinematic beat, over the span both cover;
- chance: the mean BAS over 1000 random circular shifts of the kinematic beats;
- mismatched: the same dance against each other song's music beats (mean over those songs),
  over the overlapping duration.

``dip_lag_s`` is the median signed distance from the body's speed dips to the nearest music
beat (negative: early); ``bas_true_beats`` the same BAS against the synthesiser's own beat
times. Beside it, generate's own figure for the same dance (result.json's ``body_beat``: its beat
tracker, its joints) as ``reported_bas`` / ``reported_chance``.

Rows are JSON: one per song and setting, then one summary per setting (mean BAS minus chance,
how many songs score above their mismatched control), side by side, with the machine and its
load. Generation is slow on a loaded machine: expect minutes per song.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

FPS = 60.0  # the rate kinematic beats are found at
SPEED_SIGMA_FRAMES = 5.0  # Gaussian smoothing of the mean joint speed, frames at FPS
BAS_SIGMA_S = 0.05  # Bailando's sigma: 3 frames at 60 fps
SHIFTS = 1000  # random circular shifts for the chance level
TEMPO_RANGE = (85.0, 150.0)
FIRST_SEED = 700
SR = 22050
SETTINGS = {"on": "true", "off": "false"}  # sampling.beat_phase


# ---------------------------------------------------------------- the measurement


def bas(music_beats: np.ndarray, kinematic_beats: np.ndarray, sigma: float = BAS_SIGMA_S) -> float:
    """Bailando's BAS: mean over ``music_beats`` of exp(-d^2 / 2 sigma^2), d to the nearest
    of ``kinematic_beats`` (both seconds). No music beats: NaN; no kinematic beats: 0."""
    if music_beats.size == 0:
        return float("nan")
    if kinematic_beats.size == 0:
        return 0.0
    d = np.min(np.abs(music_beats[:, None] - kinematic_beats[None, :]), axis=1)
    return float(np.mean(np.exp(-(d**2) / (2 * sigma**2))))


def chance_bas(
    music_beats: np.ndarray,
    kinematic_beats: np.ndarray,
    duration: float,
    shifts: int = SHIFTS,
    seed: int = 0,
) -> float:
    """Mean BAS of the kinematic beats circularly shifted by ``shifts`` uniform offsets in
    [0, ``duration``) (wrapped into the span), against the same music beats."""
    offsets = np.random.default_rng(seed).uniform(0.0, duration, shifts)
    scores = [bas(music_beats, np.mod(kinematic_beats + o, duration)) for o in offsets]
    return float(np.mean(scores))


def resample(positions: np.ndarray, fps: float, target: float = FPS) -> np.ndarray:
    """(F, J, 3) at ``fps`` -> (G, J, 3) at ``target`` by linear interpolation in time."""
    frames = positions.shape[0]
    t_in = np.arange(frames) / fps
    t_out = np.arange(int(np.floor(t_in[-1] * target)) + 1) / target
    flat = positions.reshape(frames, -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, c]) for c in range(flat.shape[1])], axis=1)
    return out.reshape(t_out.size, *positions.shape[1:])


def kinematic_beats(positions: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Times (s) of the local minima of the mean joint speed, smoothed by a Gaussian of
    ``SPEED_SIGMA_FRAMES`` frames; ``positions`` (F, J, 3) at ``fps``. The speed between
    frames i and i+1 is placed at (i + 0.5) / fps."""
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=2).mean(axis=1) * fps
    smooth = gaussian_filter1d(speed, SPEED_SIGMA_FRAMES, mode="nearest")
    inner = smooth[1:-1]
    # Strictly below the frame before, not above the one after: a dip whose two lowest
    # samples tie (a minimum half-way between frames) counts once, at the first of them.
    minima = 1 + np.flatnonzero((inner < smooth[:-2]) & (inner <= smooth[2:]))
    return (minima + 0.5) / fps


def dip_lag(kinematic_beats: np.ndarray, music_beats: np.ndarray) -> float:
    """Median over the kinematic beats of the signed distance (s) to the nearest music beat:
    negative where the body's speed dips come before the beats."""
    if kinematic_beats.size == 0 or music_beats.size == 0:
        return float("nan")
    d = kinematic_beats[:, None] - music_beats[None, :]
    return float(np.median(d[np.arange(d.shape[0]), np.argmin(np.abs(d), axis=1)]))


def within(beats: np.ndarray, duration: float) -> np.ndarray:
    return beats[(beats >= 0.0) & (beats <= duration)]


# ---------------------------------------------------------------- reading the inputs


def read_bvh(path: Path) -> tuple[np.ndarray, float]:
    """World positions (F, J, 3) of every joint but the end sites, and the frame rate."""
    import bvhio

    container = bvhio.readAsBvh(str(path))
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout() if not j.Name.endswith("_end")]
    frames = []
    for f in range(container.FrameCount):
        root.loadPose(f)
        frames.append([tuple(j.PositionWorld) for j in joints])
    return np.asarray(frames, dtype=np.float64), 1.0 / container.FrameTime


def music_beats(path: Path) -> tuple[np.ndarray, float, float]:
    """librosa's beat times (s), tempo (bpm) and the duration (s) of a song file."""
    import librosa

    y, sr = librosa.load(str(path), sr=SR, mono=True)
    tempo, beats = librosa.beat.beat_track(y=y, sr=sr, units="time")
    return np.asarray(beats, dtype=np.float64), float(np.atleast_1d(tempo)[0]), y.size / sr


# ---------------------------------------------------------------- the songs and the dances


@dataclass(frozen=True)
class Song:
    name: str
    path: Path
    source: str  # "synth_music(seed, tempo)" or the recording's description
    true_beats: np.ndarray | None  # the synthesiser's own beat times, s; None for a recording


@dataclass(frozen=True)
class Dance:
    song: Song
    beats: np.ndarray  # music beats of the song, s
    tempo: float  # librosa's estimate, bpm
    duration: float  # s, of the dance and the song both cover
    kinematic: np.ndarray  # kinematic beats of the dance, s
    generate_s: float | None  # None: resumed from --work
    reported: dict[str, float]  # generate's own body_beat record (result.json), for comparison


def synth_songs(folder: Path, count: int, duration: float) -> list[Song]:
    import soundfile as sf

    from cc_motiongen.data.synthetic import synth_music

    songs = []
    for k, tempo in enumerate(np.linspace(*TEMPO_RANGE, count)):
        seed = FIRST_SEED + k
        audio, true_beats = synth_music(seed, float(tempo), duration, SR)
        path = folder / f"synth-{seed}-{tempo:.0f}bpm.wav"
        if not path.is_file():  # a --work folder resumed keeps the songs its dances heard
            sf.write(str(path), audio, SR)
        songs.append(Song(path.stem, path, f"synth_music({seed}, {tempo:.1f} bpm)", true_beats))
    return songs


def finished(work: Path, song: Song, setting: str) -> bool:
    out = work / f"{song.name}.beat_phase-{setting}"
    return (out / "dance.bvh").is_file() and (out / "result.json").is_file()


def generate(song: Song, out: Path, beat_phase: str, args: argparse.Namespace) -> float | None:
    """``cc-motiongen generate --audio --bvh`` in a subprocess; returns its wall time, or
    None where ``out`` already holds a finished dance (a ``--work`` folder resumed)."""
    if (out / "dance.bvh").is_file() and (out / "result.json").is_file():
        return None
    cli = Path(sys.executable).with_name("cc-motiongen")
    cmd = [str(cli), "generate", "--audio", str(song.path), "--out", str(out)]
    cmd += ["--bvh", str(out / "dance.bvh"), "--seed", str(args.seed)]
    cmd += ["--model", str(args.model)] if args.model is not None else []
    cmd += ["--candidates", str(args.candidates)] if args.candidates is not None else []
    cmd += ["--steps", str(args.steps)] if args.steps is not None else []
    env = {**os.environ, "CCMG_SAMPLING__BEAT_PHASE": beat_phase}
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
    return time.perf_counter() - start


def measure(song: Song, bvh: Path, generate_s: float | None) -> Dance:
    positions, fps = read_bvh(bvh)
    beats, tempo, song_s = music_beats(song.path)
    at60 = resample(positions, fps)
    duration = min(song_s, (at60.shape[0] - 1) / FPS)
    return Dance(
        song,
        within(beats, duration),
        tempo,
        duration,
        within(kinematic_beats(at60), duration),
        generate_s,
        reported_body_beat(bvh.parent / "result.json"),
    )


def reported_body_beat(result: Path) -> dict[str, float]:
    """The project's own figure for the same dance: result.json's ``body_beat`` (its beat
    tracker, its decoder's joints); shown beside the independent one, never used by it."""
    record = json.loads(result.read_text()).get("body_beat") or {}
    return {k: round(float(record[k]), 3) for k in ("music_to_motion", "chance") if k in record}


def true_bas(d: Dance) -> float | None:
    """BAS against the synthesiser's own beats (librosa's are about 30 ms late on them)."""
    if d.song.true_beats is None:
        return None
    return round(bas(within(d.song.true_beats, d.duration), d.kinematic), 3)


def rows(dances: list[Dance], setting: str) -> list[dict[str, object]]:
    out = []
    for i, d in enumerate(dances):
        others = [o for j, o in enumerate(dances) if j != i]
        mismatched = [
            bas(within(o.beats, min(d.duration, o.duration)), within(d.kinematic, o.duration))
            for o in others
        ]
        out.append(
            {
                "beat_phase": setting,
                "song": d.song.name,
                "source": d.song.source,
                "tempo_bpm": round(d.tempo, 1),
                "bas": round(bas(d.beats, d.kinematic), 3),
                "chance": round(chance_bas(d.beats, d.kinematic, d.duration), 3),
                "mismatched": round(float(np.mean(mismatched)), 3) if others else None,
                "dip_lag_s": round(dip_lag(d.kinematic, d.beats), 3),
                "bas_true_beats": true_bas(d),
                "kinematic_beats_per_s": round(d.kinematic.size / d.duration, 2),
                "music_beats": int(d.beats.size),
                "duration_s": round(d.duration, 2),
                "reported_bas": d.reported.get("music_to_motion"),
                "reported_chance": d.reported.get("chance"),
                "generate_s": None if d.generate_s is None else round(d.generate_s, 1),
            }
        )
    return out


def summary(song_rows: list[dict[str, object]], setting: str) -> dict[str, object]:
    def values(key: str) -> np.ndarray:
        return np.array([float(str(r[key])) for r in song_rows if r[key] is not None])

    scored = [r for r in song_rows if r["mismatched"] is not None]
    above = sum(float(str(r["bas"])) > float(str(r["mismatched"])) for r in scored)
    margin = float(np.mean(values("bas") - values("chance")))
    return {
        "beat_phase": setting,
        "songs": len(song_rows),
        "bas": round(float(np.mean(values("bas"))), 3),
        "chance": round(float(np.mean(values("chance"))), 3),
        "bas_minus_chance": round(margin, 3),
        "mismatched": round(float(np.mean(values("mismatched"))), 3),
        "songs_above_mismatched": above,
        "target_chance_margin_0.05": margin >= 0.05,
        "target_mismatched_all_but_one": above >= len(song_rows) - 1,
        "kinematic_beats_per_s": round(float(np.mean(values("kinematic_beats_per_s"))), 2),
        "dip_lag_s": round(float(np.median(values("dip_lag_s"))), 3),
        "bas_true_beats": round(float(np.mean(values("bas_true_beats"))), 3),
        "reported_bas_minus_chance": round(
            float(np.mean(values("reported_bas") - values("reported_chance"))), 3
        ),
    }


def machine() -> dict[str, object]:
    return {
        "machine": platform.node(),
        "cpus": os.cpu_count(),
        "load_1_5_15": [round(x, 1) for x in os.getloadavg()],
        "nice": os.nice(0),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", type=Path, default=None, help="default: the bundled model")
    parser.add_argument("--songs", type=int, default=7, help="synthesised songs")
    parser.add_argument("--duration", type=float, default=24.0, help="s per synthesised song")
    parser.add_argument("--extra-audio", type=Path, nargs="*", default=[])
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=["off", "on"])
    parser.add_argument("--seed", type=int, default=0, help="generate's --seed, every song")
    parser.add_argument(
        "--no-generate",
        action="store_true",
        help="measure only the songs of --work already generated in every setting",
    )
    parser.add_argument("--candidates", type=int, default=None, help="default: generate's")
    parser.add_argument("--steps", type=int, default=None, help="DDIM steps; default: generate's")
    parser.add_argument(
        "--work", type=Path, default=None, help="keep songs and dances here (resumable)"
    )
    args = parser.parse_args()
    print(json.dumps({"start": machine(), "model": str(args.model or "bundled")}), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        songs = synth_songs(work, args.songs, args.duration)
        songs += [Song(p.stem, p, f"recording {p}", None) for p in args.extra_audio]
        dances: dict[str, list[Dance]] = {setting: [] for setting in args.settings}
        for song in songs:  # both settings of a song back to back: a cut-short run pairs
            if args.no_generate and not all(finished(work, song, s) for s in args.settings):
                continue
            for setting in args.settings:
                out = work / f"{song.name}.beat_phase-{setting}"
                dance = measure(
                    song, out / "dance.bvh", generate(song, out, SETTINGS[setting], args)
                )
                dances[setting].append(dance)
                print(
                    json.dumps(
                        {
                            "measured": song.name,
                            "beat_phase": setting,
                            "bas": round(bas(dance.beats, dance.kinematic), 3),
                            "generate_s": dance.generate_s,
                        }
                    ),
                    flush=True,
                )
        summaries = []
        for setting in args.settings:
            song_rows = rows(dances[setting], setting)
            for row in song_rows:
                print(json.dumps(row), flush=True)
            summaries.append(summary(song_rows, setting))
        for s in summaries:
            print(json.dumps(s))
    print(json.dumps({"end": machine()}))


if __name__ == "__main__":
    main()
