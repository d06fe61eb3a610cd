"""result.json as typed records (output/record.py): written record == read record, files the
previous writer wrote read back and written again byte for byte, and one error per damage."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "inference"))

from inference_fixtures import condition
from stub_model import BANK, FRAMES, make_sampler

from cc_motiongen.errors import DataError
from cc_motiongen.output.folder import jsonable, load_generation, write_generation
from cc_motiongen.output.record import (
    CatalogueRecord,
    EditRecord,
    FileRecord,
    GenerationInfo,
    InputRecord,
    ModelRecord,
    ResultFile,
    SeamJump,
    read_result,
    result_file,
)

FIXTURES = Path(__file__).parent / "fixtures"
WRITTEN_BY_THE_PREVIOUS_WRITER = ("phrase", "song", "edit")


def _bytes(record: ResultFile) -> bytes:
    """The bytes write_json gives the record's document."""
    return (json.dumps(jsonable(record.to_json()), indent=2, allow_nan=False) + "\n").encode()


def _info() -> GenerationInfo:
    seam = SeamJump(frame=60.0, velocity=0.5, velocity_ratio=1.5, acceleration=2.0,
                    acceleration_ratio=0.75)  # fmt: skip
    edit = EditRecord(source="earlier", from_s=2.0, to_s=4.5, frames=(60, 135), window=(52, 143),
                      keep_channels=("phase",), held_channels=(24,), path=None,
                      selected_candidate=3, seams=(seam,))  # fmt: skip
    return GenerationInfo(
        input=InputRecord(audio="song.flac", audio_sha256="ab" * 32),
        model=ModelRecord("model", 1200),
        sampling={
            "num_candidates": 8,
            "guidance_scale": 2.5,
            "min_passing": None,
            "solver": "ddim",
        },
        refine={"enabled": True},
        sanity={"jerk_max": 430.0},
        musicality={"accent_window": 0.25},
        edit=edit,
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[ResultFile, Path]:
    cond = condition()
    result = make_sampler(BANK, refine=True, refine_when="always").generate(cond, FRAMES)
    out = write_generation(tmp_path_factory.mktemp("g"), result, cond, info=_info())
    return result_file(result, cond, _info()), out


def test_the_record_read_back_is_the_record_written(written: tuple[ResultFile, Path]) -> None:
    record, out = written
    read = read_result(out / "result.json")
    assert read == record
    assert read.info.edit is not None and read.info.edit.seams[0].velocity_ratio == 1.5
    assert read.refinement is not None and read.candidates[0].checks
    assert load_generation(out).result == record  # the folder reader gives the same record
    assert _bytes(read) == (out / "result.json").read_bytes()


def test_a_catalogue_record_survives_the_round_trip(written: tuple[ResultFile, Path]) -> None:
    record = replace(written[0], catalogue=CatalogueRecord(
        "loop", "gs://songs/loop.flac", {"report.html": FileRecord(12, "cd" * 32)}))  # fmt: skip
    assert read_result(_bytes(record)) == record


@pytest.mark.parametrize("name", WRITTEN_BY_THE_PREVIOUS_WRITER)
def test_files_of_the_previous_writer_are_written_again_byte_for_byte(name: str) -> None:
    raw = (FIXTURES / f"{name}.result.json").read_bytes()
    record = read_result(raw, f"{name}.result.json")
    assert record.ignored == ()
    assert _bytes(record) == raw
    assert read_result(_bytes(record)) == record


def test_the_fixtures_hold_each_kind_of_generation() -> None:
    read = {n: read_result(FIXTURES / f"{n}.result.json") for n in WRITTEN_BY_THE_PREVIOUS_WRITER}
    assert read["phrase"].input.features is not None and read["phrase"].phrases == ()
    assert len(read["song"].phrases) > 1 and read["song"].details is not None
    assert read["edit"].info.edit is not None and len(read["edit"].info.edit.seams) == 2


def test_keys_added_later_may_be_absent_and_read_as_nothing() -> None:
    record = read_result(FIXTURES / "before-body-beat.result.json")
    assert record.body_beat is None and record.input.audio_sha256 is None
    assert all(p.body_beat is None for p in record.phrases)
    doc = json.loads(_bytes(record))
    assert doc["body_beat"] is None and doc["input"]["audio_sha256"] is None  # written in full


def test_unknown_top_level_keys_are_named_and_not_written_back() -> None:
    doc = json.loads((FIXTURES / "song.result.json").read_text())
    doc["from_a_newer_version"] = {"x": 1}
    record = read_result(json.dumps(doc).encode())
    assert record.ignored == ("from_a_newer_version",)
    assert "from_a_newer_version" not in record.to_json()


DROP = object()  # the damage that removes the key


def _damaged(path: tuple[str | int, ...], value: object) -> bytes:
    """The song fixture with the value at ``path`` replaced by ``value`` (or removed)."""
    doc = json.loads((FIXTURES / "song.result.json").read_text())
    place = doc
    for step in path[:-1]:
        place = place[step]
    if value is DROP:
        del place[path[-1]]
    else:
        place[path[-1]] = value
    return json.dumps(doc).encode()


@pytest.mark.parametrize(
    ("path", "value", "key", "expected", "found"),
    [
        (("metrics",), DROP, "metrics", "an object", "absent"),
        (("fps",), "thirty", "fps", "a number", "str 'thirty'"),
        (("fps",), 0, "fps", "> 0", "0"),
        (("frames",), 1.5, "frames", "an integer", "float 1.5"),
        (("schema_version",), 2, "schema_version", "1", "2"),
        (("status",), "great", "status", "ok", "'great'"),
        (("selected", "passed"), "yes", "selected.passed", "true or false", "str 'yes'"),
        (("metrics", "speed"), 1.0, "metrics.speed", "num_samples", "speed"),
        (("phrases", 1, "metrics", "best_score"), DROP, "phrases[1].metrics.best_score",
         "a number", "absent"),
        (("candidates", 0, "checks", 2, "passed"), 1, "candidates[0].checks[2].passed",
         "true, false or null", "int 1"),
        (("candidates", 0, "score", "components"), [1], "candidates[0].score.components",
         "an object", "list [1]"),
        (("input", "audio"), 3, "input.audio", "text or null", "int 3"),
        (("sampling", "steps"), [20], "sampling.steps", "text, a number", "list [20]"),
        (("phrases",), {}, "phrases", "a list", "dict {}"),
        (("condition",), None, "condition", "an object", "NoneType None"),
    ],
)  # fmt: skip
def test_each_damage_is_a_data_error_naming_file_key_expected_and_found(
    path: tuple[str | int, ...], value: object, key: str, expected: str, found: str
) -> None:
    with pytest.raises(DataError) as caught:
        read_result(_damaged(path, value), "OUT/result.json")
    error = caught.value
    assert error.file == "OUT/result.json" and error.key == key
    assert expected in str(error.expected) and found in str(error.found)


def test_a_file_that_is_not_json_is_a_data_error(tmp_path: Path) -> None:
    (tmp_path / "result.json").write_text("[1, 2]")
    with pytest.raises(DataError, match="must hold an object") as caught:
        read_result(tmp_path / "result.json")
    assert caught.value.file == str(tmp_path / "result.json")
