"""``generate --audio-dir``: a catalogue of songs, resumable, sharded over ranks.

Real runs throughout: two 8 s drum loops and a file that is not audio, the tiny model of the
session (tiny_model.py), ``--candidates 2 --steps 3``. The torchrun test launches a real
``torchrun --nproc_per_node 2`` job (gloo on the CPU) and checks that its folders are
byte-identical to one process's; the GCS test reads the songs from and writes the folders to a
real GCS emulator on 127.0.0.1 (gcs_emulator.py). The completeness rules are checked on
folders built by hand, without generating.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from song_work import EXIT_ENV, RECORD_ENV, SEGFAULT_ENV, recorded_work

from cc_motiongen.checkpoint.folder import file_entry
from cc_motiongen.commands.catalogue import (
    SUMMARY_NAME,
    check_catalogue_options,
    rank_device,
    run_catalogue,
    shard_of,
)
from cc_motiongen.commands.catalogue_store import RECORD_KEY, Destination, record_matches
from cc_motiongen.config import load_settings
from cc_motiongen.distributed import DistContext
from cc_motiongen.errors import ConfigError
from cc_motiongen.inference.generation import GenerateOptions
from cc_motiongen.manifest import MANIFEST_NAME
from cc_motiongen.output.folder import BEST_NAME, RESULT_NAME, seal_generation
from gcs_emulator import create_bucket, gcs_emulator, storage_client, upload_folder
from real_data import shared_data
from tiny_model import TinyRun

SONGS = ("loop_garzul.flac", "loop_mika.flac")
BAD = "broken.wav"
FAST = ("--candidates", "2", "--steps", "3", "--no-refine")


def options(model: Path) -> GenerateOptions:
    """Every song's options in these tests: a small draw, no refinement."""
    return GenerateOptions(model=model, num_candidates=2, steps=3, refine=False)


DATA_FILES = ("best.npy", "candidates.npz", "report.png", "report.html")
RUN_TIMEOUT_S = 600


@pytest.fixture(scope="module")
def music(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two real loops and a file with an audio name that is not audio."""
    folder = tmp_path_factory.mktemp("music")
    for name in SONGS:
        shutil.copy(shared_data("loops") / name, folder / name)
    (folder / BAD).write_bytes(b"this is not a wav file\n" * 50)
    (folder / "notes.txt").write_text("not a song")
    return folder


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    return {**env, "OMP_NUM_THREADS": "1"}


def _generate(
    music: Path, out: Path, model: Path, ranks: int | None
) -> subprocess.CompletedProcess:
    launcher = [sys.executable]
    if ranks is not None:
        launcher += ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(ranks)]
    args = ["-m", "cc_motiongen", "generate", "--audio-dir", str(music), "--out", str(out),
            "--model", str(model), *FAST]  # fmt: skip
    return subprocess.run([*launcher, *args], env=_env(), capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)  # fmt: skip


def _statuses(summary: dict) -> dict[str, str]:
    return {entry["song"]: entry["status"] for entry in summary["songs"]}


# ---------------------------------------------------------------- without generating


def test_ranks_share_the_sorted_songs_without_overlap() -> None:
    songs = [f"s{i}" for i in range(7)]
    shares = [shard_of(songs, rank, 3) for rank in range(3)]
    assert shares == [[0, 3, 6], [1, 4], [2, 5]]
    assert sorted(i for share in shares for i in share) == list(range(7))
    assert shard_of(songs, 0, 1) == list(range(7))


def test_each_rank_samples_on_its_own_gpu() -> None:
    assert rank_device("cuda", 3) == "cuda:3"  # torchrun: one GPU per local rank
    assert rank_device("cuda:1", 3) == "cuda:1"  # an explicit index is the user's choice
    assert rank_device("cpu", 3) == "cpu"
    assert rank_device("auto", 2) == ("cuda:2" if torch.cuda.is_available() else "cpu")


def test_audio_dir_refuses_a_single_song_option() -> None:
    check_catalogue_options(None, None, None)
    with pytest.raises(ConfigError, match="--audio-dir .* --audio"):
        check_catalogue_options(None, Path("song.ogg"), None)


def _folder(root: Path, stem: str, sealed: bool = True, manifest: bool = True) -> Path:
    """A folder that looks like a song's: four data files, result.json (with the catalogue's
    record or not) and, last, the manifest over the generation's files (or none)."""
    folder = root / stem
    folder.mkdir(parents=True)
    for name in DATA_FILES:
        (folder / name).write_bytes(name.encode() * 10)
    doc: dict = {"status": "ok"}
    if sealed:
        files = {n: file_entry((folder / n).read_bytes()) for n in DATA_FILES}
        doc[RECORD_KEY] = {"song": f"{stem}.ogg", "source": "x", "files": files}
    (folder / RESULT_NAME).write_text(json.dumps(doc))
    if manifest:
        seal_generation(folder)
    return folder


def test_only_a_sealed_folder_whose_files_match_is_complete(tmp_path: Path) -> None:
    out = Destination(str(tmp_path))
    _folder(tmp_path, "sealed")
    _folder(tmp_path, "plain", sealed=False)  # a plain `generate` folder, or a crash before seal
    truncated = _folder(tmp_path, "truncated")
    (truncated / "report.html").write_bytes(b"cut")
    missing = _folder(tmp_path, "missing")
    (missing / "best.npy").unlink()
    broken = _folder(tmp_path, "broken")
    (broken / RESULT_NAME).write_text('{"catalogue": ')  # result.json half written
    _folder(tmp_path, "unlisted", manifest=False)  # the manifest, written last, never came
    cut = _folder(tmp_path, "cut")
    (cut / MANIFEST_NAME).write_bytes((cut / MANIFEST_NAME).read_bytes()[:20])  # half written
    changed = _folder(tmp_path, "changed")
    (changed / BEST_NAME).write_bytes(b"other" * 3)  # a size the manifest does not list
    assert out.is_complete("sealed")
    for stem in ("plain", "truncated", "missing", "broken", "unlisted", "cut", "changed"):
        assert not out.is_complete(stem), stem
    assert not out.is_complete("absent")
    sizes = {n: 100 for n in DATA_FILES}
    assert not record_matches(b'{"catalogue": {"files": {}}}', sizes, "r")  # lists no file


def test_a_killed_songs_leftovers_are_removed_and_no_other_songs(tmp_path: Path) -> None:
    left = [".tmp-a", ".tmp-.tmp-a", ".old-a", ".old-.tmp-a"]  # staged, staged within, aside
    kept = ["a", ".tmp-ba", ".tmp-a.b", "b"]  # the song's folder, other songs' staging
    for name in left + kept:
        (tmp_path / name).mkdir()
        (tmp_path / name / "best.npy").write_bytes(b"x")
    Destination(str(tmp_path)).discard_staging("a")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)
    Destination(str(tmp_path / "absent")).discard_staging("a")  # no OUT yet: nothing to do


# ---------------------------------------------------------------- real catalogues


@pytest.mark.slow
def test_two_torchrun_ranks_write_what_one_process_writes_and_resume(
    music: Path, tiny_run: TinyRun, tmp_path: Path
) -> None:
    two, one = tmp_path / "two", tmp_path / "one"
    done = _generate(music, two, tiny_run.model, ranks=2)
    assert done.returncode == 1, done.stderr[-3000:]  # broken.wav failed, the others did not
    summary = json.loads((two / SUMMARY_NAME).read_text())
    assert [e["song"] for e in summary["songs"]] == sorted([*SONGS, BAD])
    assert _statuses(summary) == {BAD: "failed", SONGS[0]: "ok", SONGS[1]: "ok"}
    failed = next(e for e in summary["songs"] if e["status"] == "failed")
    assert "cannot decode audio" in failed["message"] and BAD in failed["message"]
    assert sorted(p.name for p in two.iterdir()) == ["loop_garzul", "loop_mika", SUMMARY_NAME]
    assert "[rank 0/2] song 1/2" in done.stdout and "[rank 1/2] song 1/1" in done.stdout
    # one process, the same songs: the same bytes whatever the number of ranks
    single = _generate(music, one, tiny_run.model, ranks=None)
    assert single.returncode == 1, single.stderr[-3000:]
    for song in ("loop_garzul", "loop_mika"):
        for name in ("best.npy", "candidates.npz"):
            assert (two / song / name).read_bytes() == (one / song / name).read_bytes(), name
        result = json.loads((two / song / RESULT_NAME).read_text())
        assert result["input"]["audio"] == str(music / f"{song}.flac")
        assert Destination(str(two)).is_complete(song)
    # run again: finished songs are skipped, the bad file fails again, a partial folder is redone
    first = (two / "loop_mika" / "best.npy").stat().st_mtime_ns
    (two / "loop_garzul" / "report.png").write_bytes(b"partial")
    again = _generate(music, two, tiny_run.model, ranks=2)
    assert again.returncode == 1, again.stderr[-3000:]
    summary = json.loads((two / SUMMARY_NAME).read_text())
    assert _statuses(summary) == {BAD: "failed", SONGS[0]: "ok", SONGS[1]: "skipped-done"}
    assert (two / "loop_mika" / "best.npy").stat().st_mtime_ns == first
    redone = (two / "loop_garzul" / "best.npy").read_bytes()
    assert redone == (one / "loop_garzul" / "best.npy").read_bytes()
    assert not list(two.glob("summary-rank*")) and not list(two.glob(".tmp-*"))


@pytest.mark.slow
def test_a_catalogue_in_a_bucket_reads_and_writes_gs(
    music: Path, tiny_run: TinyRun, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = load_settings()
    single = DistContext()
    with gcs_emulator() as host:
        create_bucket(host, "songs")
        upload_folder(host, music, "songs", "in")
        out = "gs://songs/out/run1"
        lines: list[str] = []
        outcomes = run_catalogue("gs://songs/in", out, settings, single, options(tiny_run.model),
                                 echo=lines.append)  # fmt: skip
        assert {o.song: o.status for o in outcomes} == {BAD: "failed", SONGS[0]: "ok",
                                                        SONGS[1]: "ok"}  # fmt: skip
        assert outcomes[1].out == f"{out}/loop_garzul" and len(lines) == 3
        bucket = storage_client(host).bucket("songs")
        names = sorted(b.name for b in bucket.list_blobs(prefix="out/run1/"))
        assert "out/run1/summary.json" in names and "out/run1/loop_mika/report.html" in names
        summary = json.loads(bucket.blob("out/run1/summary.json").download_as_bytes())
        assert _statuses(summary) == {o.song: o.status for o in outcomes}
        result = json.loads(bucket.blob("out/run1/loop_mika/result.json").download_as_bytes())
        assert result["input"]["audio"] == "gs://songs/in/loop_mika.flac"
        # an upload cut short (result.json gone) is not done; the other song is skipped
        bucket.blob("out/run1/loop_garzul/result.json").delete()
        outcomes = run_catalogue("gs://songs/in", out, settings, single, options(tiny_run.model),
                                 echo=lines.append)  # fmt: skip
        assert {o.song: o.status for o in outcomes} == {BAD: "failed", SONGS[0]: "ok",
                                                        SONGS[1]: "skipped-done"}  # fmt: skip
        garzul = bucket.blob("out/run1/loop_garzul/best.npy").download_as_bytes()
    local = tmp_path / "local"
    record = tmp_path / "loads.txt"
    monkeypatch.setenv(RECORD_ENV, str(record))
    run_catalogue(str(music), str(local), settings, single, options(tiny_run.model),
                  echo=lines.append, work=recorded_work)  # fmt: skip
    assert (local / "loop_garzul" / "best.npy").read_bytes() == garzul
    # one child for the three songs: the model loaded once there, on the rank's device, reused
    loads = [line.split() for line in record.read_text().splitlines()]
    assert [stem for *_, stem in loads] == ["broken", "loop_garzul", "loop_mika"]
    assert len({(pid, model) for pid, model, _, _ in loads}) == 1
    assert {device for _, _, device, _ in loads} == {rank_device(settings.device, 0)}
    assert os.getpid() not in {int(pid) for pid, *_ in loads}  # not in this process


@pytest.mark.slow
def test_a_song_whose_process_dies_is_failed_and_the_catalogue_goes_on(
    music: Path, tiny_run: TinyRun, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real SIGSEGV in the child once a song is staged, a real exit of another: each song
    fails with how its process ended, nothing is left staged, the next songs go on in a fresh
    child; a rerun skips the done song and generates the failed ones again."""
    settings, out, record = load_settings(), tmp_path / "out", tmp_path / "loads.txt"
    monkeypatch.setenv(RECORD_ENV, str(record))
    monkeypatch.setenv(SEGFAULT_ENV, "loop_garzul")
    monkeypatch.setenv(EXIT_ENV, "broken")
    lines: list[str] = []
    outcomes = run_catalogue(str(music), str(out), settings, DistContext(), options(tiny_run.model),
                             echo=lines.append, work=recorded_work)  # fmt: skip
    by_song = {o.song: o for o in outcomes}
    assert {o.song: o.status for o in outcomes} == {BAD: "failed", SONGS[0]: "failed",
                                                    SONGS[1]: "ok"}  # fmt: skip
    assert "killed by SIGSEGV (exit -11)" in by_song[SONGS[0]].message
    assert "exited with status 3" in by_song[BAD].message
    summary = json.loads((out / SUMMARY_NAME).read_text())
    assert {e["song"]: e["message"] for e in summary["songs"]} == {
        o.song: o.message for o in outcomes
    }
    assert sorted(p.name for p in out.iterdir()) == ["loop_mika", SUMMARY_NAME]  # no .tmp-*
    assert Destination(str(out)).is_complete("loop_mika")
    assert "loop_garzul.flac: failed" in lines[1] and "SIGSEGV" in lines[1]
    # each death took its child: three songs, three children, each loading the model
    pids = [line.split()[0] for line in record.read_text().splitlines()]
    assert len(set(pids)) == 3
    # a rerun without the faults: the done song skipped, the failed ones generated again
    monkeypatch.delenv(SEGFAULT_ENV)
    monkeypatch.delenv(EXIT_ENV)
    again = run_catalogue(str(music), str(out), settings, DistContext(), options(tiny_run.model),
                          echo=lines.append, work=recorded_work)  # fmt: skip
    assert {o.song: o.status for o in again} == {BAD: "failed", SONGS[0]: "ok",
                                                 SONGS[1]: "skipped-done"}  # fmt: skip
    assert "cannot decode audio" in {o.song: o for o in again}[BAD].message  # its own error now
    assert Destination(str(out)).is_complete("loop_garzul") and not list(out.glob(".tmp-*"))
