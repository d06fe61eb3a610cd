"""Speed and tempo accuracy of the audio front end (docs/inputs.md).

Prints one JSON object. Speeds are seconds of audio processed per second of wall time
(``x_realtime``, best of ``--repeats``), measured side by side on the same signal:

* ``features``: the 163-channel stack (:func:`compute_features`);
* ``beats``: our tempo, beat and downbeat tracker (:func:`track_beats`);
* ``librosa_beat_track``: ``librosa.beat.beat_track`` with its defaults, the baseline;
* ``analysis``: the whole in-memory song analysis (features + beats + phrases);
* ``featurize_file``: decode an OGG file + analysis + writing the phrases;
* ``corpus_s_per_track``: one built-in-corpus track of 30 s (synthesis, features, motion, write).

``tempo_error_pct`` gives, per loop of ``../shared/data/loops`` tiled to 30 s, the relative
tempo error of ours and of librosa's defaults against the tempo the loop's length implies.
Run: ``python benchmarks/bench_features.py [--seconds 60 --repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import librosa
import numpy as np
import soundfile as sf

from cc_motiongen.config import AudioConfig, MotionConfig
from cc_motiongen.data.features import analyze_signal, compute_features, featurize
from cc_motiongen.data.synthetic import synth_music, synth_track
from cc_motiongen.data.tempo import track_beats
from cc_motiongen.device import capabilities

LOOPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "loops"
LOOP_BEATS = {
    "loop_garzul": 16,
    "loop_mika": 16,
    "loop_safari": 16,
    "loop_tabla": 16,
    "loop_amen_full": 16,
    "loop_amen": 4,
    "loop_breakbeat": 4,
}


def best_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def tiled(path: Path, sr: int, seconds: float) -> tuple[np.ndarray, float]:
    data, rate = sf.read(path, dtype="float32", always_2d=True)
    y = librosa.resample(data.mean(axis=1), orig_sr=rate, target_sr=sr)
    return np.tile(y, int(np.ceil(seconds * sr / y.size)))[: int(seconds * sr)], data.shape[
        0
    ] / rate


def tempo_errors(audio: AudioConfig) -> dict[str, dict[str, float]]:
    out = {}
    for name, beats in LOOP_BEATS.items():
        path = LOOPS / f"{name}.flac"
        if not path.is_file():
            continue
        y, length = tiled(path, audio.sample_rate, 30.0)
        truth = 60.0 * beats / length
        ours = track_beats(y, audio).tempo
        base = float(np.atleast_1d(librosa.beat.beat_track(y=y, sr=audio.sample_rate)[0])[0])
        out[name] = {
            "truth_bpm": round(truth, 3),
            "ours_bpm": round(ours, 3),
            "ours_pct": round(100 * (ours / truth - 1), 3),
            "librosa_default_bpm": round(base, 3),
            "librosa_default_pct": round(100 * (base / truth - 1), 3),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    audio = AudioConfig()
    y, _ = synth_music(0, 123.0, args.seconds, audio.sample_rate)
    speed = {
        "features": best_time(lambda: compute_features(y, audio), args.repeats),
        "beats": best_time(lambda: track_beats(y, audio), args.repeats),
        "librosa_beat_track": best_time(
            lambda: librosa.beat.beat_track(y=y, sr=audio.sample_rate), args.repeats
        ),
        "analysis": best_time(lambda: analyze_signal(y, audio, progress=False), args.repeats),
    }
    with tempfile.TemporaryDirectory() as tmp:
        song = Path(tmp) / "song.ogg"
        sf.write(song, y, audio.sample_rate, format="OGG", subtype="VORBIS")
        speed["featurize_file"] = best_time(
            lambda: featurize(song, Path(tmp) / "out", audio, progress=False), args.repeats
        )
        corpus_s = best_time(
            lambda: synth_track(Path(tmp) / "corpus", "t", 0, audio, MotionConfig()), args.repeats
        )
    result = {
        "audio_seconds": args.seconds,
        "x_realtime": {k: round(args.seconds / v, 1) for k, v in speed.items()},
        "beats_vs_librosa_default_time": round(speed["beats"] / speed["librosa_beat_track"], 2),
        "corpus_s_per_track": round(corpus_s, 3),
        "tempo_error_pct": tempo_errors(audio),
        "machine": platform.processor() or platform.machine(),
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
