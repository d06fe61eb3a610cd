"""A hostile user's sweep of the command line, as one table: every bad output path, damaged
generation folder, bad edit, bad value and misleading input of the sweep is refused before the
work with exit status 2 and one line that names the file (or the option), what was expected
and what was found, and no traceback.

The commands run in-process through the console entry point (``cli.main``, the same code path
as the installed script, with its own error handling), on a tiny model trained in the session
(tiny_model.py) and an 8 s song; a damaged folder is a copy of a real generation folder with
one file changed, its manifest left as it was or re-sealed (so the reader's own checks of the
content are what refuse it).
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from cc_motiongen import cli as entry
from cc_motiongen.output.folder import load_generation, seal_generation
from cli_runner import cli
from context_fixtures import write_song
from real_data import shared_data
from tiny_model import TinyRun

pytestmark = pytest.mark.slow
FAST = ("--candidates", "2", "--steps", "2")


@dataclass(frozen=True)
class Sweep:
    root: Path
    run: TinyRun
    song: Path  # the song of ``prev``
    other: Path  # another song of the same length
    prev: Path  # a real generation folder of ``song``
    file: Path  # a plain file where a folder goes


def _bvh(path: Path, joints: str, channels: int, frames: int) -> Path:
    rows = "\n".join(" ".join(["0", "90", str(i)] + ["0"] * (channels - 3)) for i in range(frames))
    text = f"HIERARCHY\n{joints}\nMOTION\nFrames: {frames}\nFrame Time: 0.033333\n{rows}\n"
    path.write_text(text)
    return path


ROOT_ONLY = """ROOT Hips
{ OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  End Site { OFFSET 0 1 0 } }"""
THREE_JOINTS = """ROOT Hips
{ OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine { OFFSET 0 1 0 CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head { OFFSET 0 1 0 CHANNELS 3 Zrotation Xrotation Yrotation
      End Site { OFFSET 0 1 0 } } } }"""


def two_frame_cmu(path: Path) -> Path:
    """A real CMU take cut to its first two frames."""
    lines = (shared_data("mocap") / "131_01.bvh").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Frame Time"))
    head = [line for line in lines[: start - 1]]
    path.write_text("\n".join([*head, "Frames: 2", lines[start], *lines[start + 1 : start + 3]]))
    return path


@pytest.fixture(scope="module")
def sweep(tiny_run: TinyRun, tmp_path_factory: pytest.TempPathFactory) -> Sweep:
    root = tmp_path_factory.mktemp("sweep")
    song = write_song(root / "song.wav", seconds=8.0, seed=4)
    other = write_song(root / "other.wav", seconds=8.0, seed=9)
    prev = root / "prev"
    done = cli("generate", "--model", tiny_run.model, "--audio", song, "--out", prev, *FAST)
    assert done.returncode == 0, done.stderr
    (root / "file").write_text("a file, not a folder\n")
    _bvh(root / "root_only.bvh", ROOT_ONLY, 6, 40)
    _bvh(root / "three_joints.bvh", THREE_JOINTS, 12, 40)
    two_frame_cmu(root / "two_frames.bvh")
    tone = 0.3 * np.sin(2 * np.pi * 440 * np.arange(3 * 22050) / 22050)
    sf.write(root / "full.ogg", tone.astype(np.float32), 22050, format="OGG", subtype="VORBIS")
    (root / "malformed.ogg").write_bytes((root / "full.ogg").read_bytes()[:2000])
    (root / "song_dir").mkdir()
    phrase_alone = root / "lone_track"
    phrase_alone.mkdir()
    shutil.copy(tiny_run.phrase, phrase_alone / tiny_run.phrase.name)
    return Sweep(root, tiny_run, song, other, prev, root / "file")


# ---------------------------------------------------------------- damaging a copy of a folder


def damaged(sweep: Sweep, tmp: Path, change: Callable[[Path], None], reseal: bool) -> Path:
    """A copy of the real generation folder with ``change`` applied (manifest re-sealed or
    not)."""
    out = tmp / "damaged"
    shutil.copytree(sweep.prev, out)
    change(out)
    if reseal:
        seal_generation(out)
    return out


def _result(edit: Callable[[dict], object]) -> Callable[[Path], None]:
    """result.json replaced by ``edit(doc)``."""

    def change(out: Path) -> None:
        doc = json.loads((out / "result.json").read_text())
        doc = edit(doc)
        (out / "result.json").write_text(json.dumps(doc))

    return change


def _best(make: Callable[[np.ndarray], np.ndarray], pickle: bool = False) -> Callable[[Path], None]:
    def change(out: Path) -> None:
        best = np.load(out / "best.npy")
        np.save(out / "best.npy", make(best), allow_pickle=pickle)

    return change


def _truncate(name: str) -> Callable[[Path], None]:
    def change(out: Path) -> None:
        data = (out / name).read_bytes()
        (out / name).write_bytes(data[: len(data) // 2])

    return change


def _drop(key: str) -> Callable[[dict], dict]:
    return lambda doc: {k: v for k, v in doc.items() if k != key}


def _set(key: str, value: object) -> Callable[[dict], dict]:
    return lambda doc: {**doc, key: value}


def _nan_fps(out: Path) -> None:
    text = (out / "result.json").read_text()
    doc = json.loads(text)
    doc["fps"] = float("nan")
    (out / "result.json").write_text(json.dumps(doc))  # json writes NaN: not strict JSON


def _no_manifest(out: Path) -> None:
    (out / "MANIFEST.json").unlink()


def _mixed(out: Path) -> None:  # a killed run: a new best.npy beside the old files
    np.save(out / "best.npy", np.zeros((40, 25), dtype=np.float32))


def _nan_frames(best: np.ndarray) -> np.ndarray:
    best = best.copy()
    best[5] = np.nan
    return best


def _object_array(best: np.ndarray) -> np.ndarray:
    return np.array([best, "pickled"], dtype=object)


# (id, change, reseal, words the message holds, the file it names)
DAMAGE = [
    ("no-manifest", _no_manifest, False, "no MANIFEST.json", ""),
    ("mixed-folder", _mixed, False, "differs from the manifest", "best.npy"),
    ("truncated-best", _truncate("best.npy"), False, "differs from the manifest", "best.npy"),
    ("truncated-best-sealed", _truncate("best.npy"), True, "cannot read", "best.npy"),
    ("pickled-best", _best(_object_array, pickle=True), True, "never pickled", "best.npy"),
    ("best-1xFx25", _best(lambda b: b[None]), True, "expected: (F, 25)", "best.npy"),
    ("truncated-npz", _truncate("candidates.npz"), True, "cannot read", "candidates.npz"),
    ("result-list", _result(lambda doc: [doc]), True, "must hold an object", "result.json"),
    ("no-fps", _result(_drop("fps")), True, "key: fps", "result.json"),
    ("no-candidates", _result(_drop("candidates")), True, "key: candidates", "result.json"),
    ("no-input", _result(_drop("input")), True, "key: input", "result.json"),
    ("fps-abc", _result(_set("fps", "abc")), True, "found: str 'abc'", "result.json"),
    ("fps-nan", _nan_fps, True, "NaN", "result.json"),
    ("fps-zero", _result(_set("fps", 0)), True, "positive finite", "result.json"),
]
READERS = {
    "report": lambda out, tmp: ["report", out],
    "export": lambda out, tmp: ["export", out, "--bvh", tmp / "d.bvh"],
    "render": lambda out, tmp: ["render", out, "--mp4", tmp / "d.mp4"],
}


def edit_args(sweep: Sweep, prev: Path, tmp: Path, *extra: str) -> list[object]:
    return [
        "generate",
        "--model",
        sweep.run.model,
        "--audio",
        sweep.song,
        "--out",
        tmp / "edited",
        "--edit",
        prev,
        "--from",
        "1",
        "--to",
        "2",
        *FAST,
        *extra,
    ]


def _edit_of(change: Callable[[Path], None], reseal: bool = True) -> Callable[..., list]:
    return lambda s, tmp: edit_args(s, damaged(s, tmp, change, reseal), tmp)


def _edit_other_song(s: Sweep, tmp: Path) -> list[object]:
    args = edit_args(s, s.prev, tmp)
    args[args.index(s.song)] = s.other  # another song of the same length
    return args


def _names_no_hash(doc: dict) -> dict:
    return {**doc, "input": {"audio": "/music/another.wav", "features": None}}  # an old record


def _write_config(tmp: Path, text: str) -> Path:
    (tmp / "c.yaml").write_text(text)
    return tmp / "c.yaml"


# (id, argv builder, words the message holds, what names the culprit: a path or an option)
Case = tuple[str, Callable[[Sweep, Path], list[object]], str, Callable[[Sweep, Path], str]]
WRITERS: dict[str, Callable[[Sweep, Path], list[object]]] = {
    "generate": lambda s, out: [
        "generate",
        "--model",
        s.run.model,
        "--features",
        s.run.phrase,
        "--out",
        out,
        *FAST,
    ],
    "demo": lambda s, out: ["demo", "--model", s.run.model, "--out", out],
    "featurize": lambda s, out: ["featurize", s.song, "--out", out],
    "encode-bvh": lambda s, out: ["encode-bvh", s.root / "three_joints.bvh", "--out", out],
    "synth-data": lambda s, out: ["synth-data", "--tracks", "1", "--out", out],
}
NOT_WRITABLE = Path("/sys/ccmg-out")  # a read-only file system, even for a privileged user
OUT_PLACES: dict[str, tuple[Callable[[Sweep], Path], str]] = {
    "file": (lambda s: s.file, "found: a file"),
    "under-file": (lambda s: s.file / "sub", "lies under the file"),
    "not-writable": (lambda s: NOT_WRITABLE, "cannot be written"),
}


def output_cases() -> list[Case]:
    """Every writing command with --out on a file, under a file and on a read-only place."""
    cases: list[Case] = []
    for cmd, build in WRITERS.items():
        for where, (place, words) in OUT_PLACES.items():
            args = lambda s, t, b=build, p=place: b(s, p(s))  # noqa: E731
            culprit = lambda s, t, p=place: f"file: {p(s)} |"  # noqa: E731
            cases.append((f"{cmd}-out-{where}", args, words, culprit))
    return cases


def _shorter(out: Path) -> None:  # a generation of a shorter song: both files agree
    np.save(out / "best.npy", np.load(out / "best.npy")[:-10])
    doc = json.loads((out / "result.json").read_text())
    doc["frames"] -= 10
    (out / "result.json").write_text(json.dumps(doc))


CASES: list[Case] = [
    # output paths: a file, under a file, not writable, checked before any generation
    *output_cases(),
    (
        "generate-out-other-files",
        lambda s, t: [
            "generate",
            "--model",
            s.run.model,
            "--features",
            s.run.phrase,
            "--out",
            s.root / "lone_track",
            *FAST,
        ],
        "holds other files",
        lambda s, t: str(s.root / "lone_track"),
    ),
    (
        "export-bvh-missing-folder",
        lambda s, t: ["export", s.prev, "--bvh", t / "no/such/x.bvh"],
        "does not exist",
        lambda s, t: str(t / "no/such/x.bvh"),
    ),
    (
        "export-bvh-onto-folder",
        lambda s, t: ["export", s.prev, "--bvh", t],
        "is a folder",
        lambda s, t: str(t),
    ),
    (
        "render-mp4-onto-folder",
        lambda s, t: ["render", s.prev, "--mp4", t],
        "is a folder",
        lambda s, t: str(t),
    ),
    (
        "render-mp4-missing-folder",
        lambda s, t: ["render", s.prev, "--mp4", t / "no/such/x.mp4"],
        "does not exist",
        lambda s, t: str(t / "no/such/x.mp4"),
    ),
    # damaged folders, read by each of report, export and render
    *[
        (
            f"{reader}-{name}",
            lambda s, t, c=change, r=reseal, a=args: a(damaged(s, t, c, r), t),
            words,
            lambda s, t, f=file: str(t / "damaged" / f).rstrip("/"),
        )
        for reader, args in READERS.items()
        for name, change, reseal, words, file in DAMAGE
    ],
    # edits of another song, of a damaged or non-finite earlier result
    (
        "edit-from-nan",
        lambda s, t: [*edit_args(s, s.prev, t), "--from", "nan"],
        "finite",
        lambda s, t: "key: --from",
    ),
    (
        "edit-mixed-folder",
        _edit_of(_mixed, reseal=False),
        "differs from the manifest",
        lambda s, t: str(t / "damaged" / "best.npy"),
    ),
    (
        "edit-result-list",
        _edit_of(_result(lambda doc: [doc])),
        "must hold an object",
        lambda s, t: str(t / "damaged" / "result.json"),
    ),
    ("edit-other-song", _edit_other_song, "another song", lambda s, t: str(s.prev)),
    (
        "edit-names-other-song",
        _edit_of(_result(_names_no_hash)),
        "another song",
        lambda s, t: str(t / "damaged" / "result.json"),
    ),
    (
        "edit-other-fps",
        _edit_of(_result(_set("fps", 25.0))),
        "another frame rate",
        lambda s, t: str(t / "damaged" / "result.json"),
    ),
    (
        "edit-nan-frames",
        _edit_of(_best(_nan_frames)),
        "non-finite frames",
        lambda s, t: str(t / "damaged" / "best.npy"),
    ),
    (
        "edit-other-length",
        _edit_of(_shorter),
        "this song's length",
        lambda s, t: str(t / "damaged" / "best.npy"),
    ),
    # strict values
    (
        "guidance-inf",
        lambda s, t: [
            "generate",
            "--features",
            s.run.phrase,
            "--out",
            t / "g",
            "--guidance",
            "inf",
        ],
        "finite",
        lambda s, t: "key: --guidance",
    ),
    (
        "eta-nan",
        lambda s, t: ["generate", "--features", s.run.phrase, "--out", t / "g", "--eta", "nan"],
        "finite",
        lambda s, t: "key: --eta",
    ),
    (
        "steps-true",
        lambda s, t: [
            "generate",
            "--model",
            s.run.model,
            "--features",
            s.run.phrase,
            "--out",
            t / "g",
            "--config",
            _write_config(t, "sampling:\n  steps: true\n"),
        ],
        "boolean",
        lambda s, t: "key: sampling.steps",
    ),
    (
        "candidates-true",
        lambda s, t: [
            "config",
            "show",
            "--config",
            _write_config(t, "sampling:\n  num_candidates: true\n"),
        ],
        "boolean",
        lambda s, t: "key: sampling.num_candidates",
    ),
    (
        "guidance-inf-config",
        lambda s, t: [
            "config",
            "show",
            "--config",
            _write_config(t, "sampling:\n  guidance_scale: .inf\n"),
        ],
        "finite",
        lambda s, t: "key: sampling.guidance_scale",
    ),
    *[
        (
            f"{cmd}-option-fps-{fps}",
            lambda s, t, c=cmd, f=fps, o=out: [c, s.prev, o, t / "x", "--fps", f],
            "1 <= fps <= 240",
            lambda s, t: "key: --fps",
        )
        for cmd, out in (("export", "--bvh"), ("render", "--mp4"))
        for fps in ("1e-9", "100000", "nan")
    ],
    (
        "evaluate-grid-nan",
        lambda s, t: [
            "evaluate",
            "--model",
            s.run.model,
            "--data",
            s.run.corpus,
            "--out",
            t / "ev",
            "--grid",
            "2x5xnan",
        ],
        "finite guidance",
        lambda s, t: "key: --grid",
    ),
    (
        "synth-data-tracks-0",
        lambda s, t: ["synth-data", "--out", t / "c", "--tracks", "0"],
        "writes nothing",
        lambda s, t: "key: --tracks",
    ),
    # degenerate BVH takes, each error naming its file
    *[
        (
            f"encode-bvh-{name}",
            lambda s, t, n=name: ["encode-bvh", s.root / f"{n}.bvh", "--out", t / "c"],
            words,
            lambda s, t, n=name: str(s.root / f"{n}.bvh"),
        )
        for name, words in (
            ("root_only", "no joints below its root"),
            ("three_joints", "no joints below its root"),
            ("two_frames", "too short"),
        )
    ],
    # misleading messages: a folder called a folder, a song given as features, ...
    (
        "score-folder",
        lambda s, t: ["score", s.root / "song_dir"],
        "is a folder",
        lambda s, t: str(s.root / "song_dir"),
    ),
    (
        "generate-audio-folder",
        lambda s, t: [
            "generate",
            "--audio",
            s.root / "song_dir",
            "--out",
            t / "g",
            "--model",
            s.run.model,
        ],
        "is a folder",
        lambda s, t: str(s.root / "song_dir"),
    ),
    (
        "featurize-folder",
        lambda s, t: ["featurize", s.root / "song_dir", "--out", t / "c"],
        "is a folder",
        lambda s, t: str(s.root / "song_dir"),
    ),
    (
        "encode-bvh-folder",
        lambda s, t: ["encode-bvh", s.root / "song_dir", "--out", t / "c"],
        "is a folder",
        lambda s, t: str(s.root / "song_dir"),
    ),
    (
        "config-folder",
        lambda s, t: ["config", "show", "--config", s.root / "song_dir"],
        "is a folder",
        lambda s, t: str(s.root / "song_dir"),
    ),
    (
        "phrase-without-metadata",
        lambda s, t: [
            "generate",
            "--model",
            s.run.model,
            "--features",
            s.root / "lone_track" / s.run.phrase.name,
            "--out",
            t / "g",
        ],
        "no metadata.json",
        lambda s, t: f"file: {s.root / 'lone_track'} |",
    ),
    (
        "features-song",
        lambda s, t: ["generate", "--model", s.run.model, "--features", s.song, "--out", t / "g"],
        "given with --audio",
        lambda s, t: str(s.song),
    ),
    (
        "malformed-ogg",
        lambda s, t: ["featurize", s.root / "malformed.ogg", "--out", t / "c"],
        "malformed",
        lambda s, t: str(s.root / "malformed.ogg"),
    ),
]


def run_main(args: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``cc-motiongen ARGS`` through the console entry point, in this process."""
    argv = sys.argv
    sys.argv = ["cc-motiongen", *map(str, args)]
    try:
        entry.main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = argv
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "words", "culprit"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_each_bad_input_is_one_typed_line_before_the_work(
    sweep: Sweep,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: Callable[[Sweep, Path], list[object]],
    words: str,
    culprit: Callable[[Sweep, Path], str],
) -> None:
    code, err = run_main(args(sweep, tmp_path), capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    assert words in lines[0], lines[0]
    assert culprit(sweep, tmp_path) in lines[0], lines[0]
    assert "expected: " in lines[0] or "key: --" in lines[0], lines[0]
    assert not (tmp_path / "edited").exists() and not (tmp_path / "g").exists()


def test_the_table_covers_the_sweep() -> None:
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))
    assert len(ids) >= 90  # 15 output paths, 42 damaged folders, 8 edits, values, messages


def test_generate_into_an_earlier_folder_replaces_it_whole_and_says_so(
    sweep: Sweep, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    shutil.copytree(sweep.prev, out)  # an earlier generation of the song
    (out / "stale.txt").write_text("the earlier run's")
    args = ["generate", "--model", sweep.run.model, "--features", sweep.run.phrase, "--out", out]
    code, err = run_main([*args, *FAST], capsys)
    assert code == 0, err
    assert f"note: replaced the earlier generation folder {out} as a whole" in err
    assert not (out / "stale.txt").exists()
    data = load_generation(out)  # complete, and the phrase's, not the song's
    assert data.input.features == str(sweep.run.phrase)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_demo_honours_the_config_file_and_the_environment(
    sweep: Sweep,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    config = _write_config(tmp_path, "sampling:\n  num_candidates: 3\n")
    monkeypatch.setenv("CCMG_SAMPLING__STEPS", "2")
    out = tmp_path / "demo"
    code, err = run_main(["demo", "--model", sweep.run.model, "--out", out, "--config", config],
                         capsys)  # fmt: skip
    assert code == 0, err
    doc = load_generation(out).result
    assert doc.info.sampling is not None
    assert (doc.info.sampling["num_candidates"], doc.info.sampling["steps"]) == (3, 2)
    assert doc.input.audio == str(out / "music.wav")  # where the music is, after the swap
    assert {"music.wav", "dance.bvh", "dance.mp4", "report.html"} <= {p.name for p in out.iterdir()}
