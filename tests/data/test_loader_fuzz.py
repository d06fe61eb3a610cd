"""Property tests: whatever bytes or documents arrive, only the package's typed errors come out."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from phrase_files import audio_arrays, motion_array, npy_bytes, npz_bytes, phrase_entry, write_track

from cc_motiongen.data.loader import AUDIO_KEYS, PhraseLoader
from cc_motiongen.data.safe_arrays import ArrayLimits, read_npy, read_npz
from cc_motiongen.data.schema import parse_metadata, validate_metadata
from cc_motiongen.errors import CCMGError, DataError

LIMITS = ArrayLimits(max_elements=10**6, max_bytes=2**22)
FAST = settings(
    max_examples=int(os.environ.get("FUZZ_EXAMPLES", "50")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4)
    ),
    max_leaves=20,
)
FIELDS = ["track_id", "tempo", "key", "mode", "style", "audio_fps", "motion_fps", "phrases"]
PHRASE_FIELDS = [
    "phrase_id",
    "start_time",
    "end_time",
    "duration",
    "num_bars",
    "tempo",
    "beat_times",
    "section",
]


def valid_doc() -> dict:
    return {
        "track_id": "t1",
        "tempo": 120.0,
        "phrases": [
            phrase_entry("p0", 0.0, 2.0, beat_times=[0.0, 0.5]),
            phrase_entry("p1", 2.0, 2.0),
        ],
    }


@st.composite
def mutated_docs(draw: st.DrawFn) -> dict:
    """A valid document with a few fields replaced by arbitrary JSON values."""
    doc = valid_doc()
    for _ in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            doc[draw(st.sampled_from([*FIELDS, "extra"]))] = draw(json_values)
        else:
            phrases = doc.get("phrases")
            target = (
                phrases[draw(st.integers(0, len(phrases) - 1))]
                if isinstance(phrases, list) and phrases
                else None
            )
            if isinstance(target, dict):
                target[draw(st.sampled_from(PHRASE_FIELDS))] = draw(json_values)
    return doc


@FAST
@given(doc=json_values)
def test_arbitrary_json_values_give_data_errors(doc: object) -> None:
    try:
        validate_metadata(doc, "m.json")
    except DataError as exc:
        assert exc.file == "m.json"


@FAST
@given(doc=mutated_docs())
def test_mutated_metadata_is_accepted_or_rejected_with_a_path(doc: dict) -> None:
    raw = json.dumps(doc, allow_nan=True).encode()
    try:
        meta = parse_metadata(raw, "m.json")
    except DataError as exc:
        assert exc.key is None or exc.key.startswith("$")
        return
    for phrase in meta.phrases:  # whatever passes satisfies the rules
        assert 0 <= phrase.start_time < phrase.end_time
        assert all(np.isfinite(phrase.beat_times or []))


@FAST
@given(raw=st.binary(max_size=2048))
def test_random_bytes_as_npy_or_npz_give_data_errors(raw: bytes) -> None:
    for reader in (
        lambda: read_npy(raw, "x.npy", LIMITS),
        lambda: read_npz(raw, "x.npz", LIMITS, AUDIO_KEYS),
    ):
        with contextlib.suppress(DataError):
            reader()


def _valid_npz() -> bytes:
    return npz_bytes(audio_arrays(8, np.random.default_rng(0)))


def _valid_npy() -> bytes:
    return npy_bytes(motion_array(8, np.random.default_rng(0)))


@FAST
@given(data=st.data())
def test_corrupted_valid_archives_give_data_errors_or_float_arrays(data: st.DataObject) -> None:
    raw = bytearray(data.draw(st.sampled_from([_valid_npz(), _valid_npy()])))
    for _ in range(data.draw(st.integers(1, 8))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(len(raw) // 2, len(raw)))
    raw = bytes(raw[:cut])
    try:
        arrays = (
            read_npz(raw, "x.npz", LIMITS, AUDIO_KEYS)
            if raw[:2] == b"PK"
            else {"x": read_npy(raw, "x.npy", LIMITS)}
        )
    except DataError:
        return
    assert all(a.dtype.kind == "f" and a.dtype.isnative for a in arrays.values())


@FAST
@given(audio=st.binary(max_size=512), motion=st.binary(max_size=512), meta=mutated_docs())
def test_loader_end_to_end_only_raises_typed_errors(
    audio: bytes, motion: bytes, meta: dict
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        folder = write_track(root, "t1", phrases=2)
        (folder / "p000.audio.npz").write_bytes(audio)
        (folder / "p001.motion.npy").write_bytes(motion)
        (folder / "metadata.json").write_text(json.dumps({**meta, "track_id": "t1"}))
        try:
            loader = PhraseLoader(str(root))
            for i in range(len(loader)):
                with contextlib.suppress(DataError):
                    loader.load(i)
        except CCMGError as exc:
            assert isinstance(exc, DataError)


DESCRS = ["<f4", ">f8", "<f2", "|O", "<i4", "|V8", "<U3", "|b1", "<c8", "<f16", "[('a', '<f4')]"]


@st.composite
def forged_headers(draw: st.DrawFn) -> bytes:
    """``.npy`` bytes whose header fields (dtype, shape, order) and payload are arbitrary."""
    shape = tuple(draw(st.lists(st.integers(-5, 10**13), max_size=4)))
    descr = draw(st.sampled_from(DESCRS))
    descr_text = descr if descr.startswith("[") else repr(descr)
    header = (
        f"{{'descr': {descr_text}, 'fortran_order': {draw(st.booleans())}, 'shape': {shape!r}, }}"
    )
    header += " " * ((-len(header) - 11) % 64) + "\n"
    version = draw(st.sampled_from([b"\x01\x00", b"\x02\x00", b"\x03\x00", b"\x09\x09"]))
    length = (
        len(header).to_bytes(2, "little")
        if version == b"\x01\x00"
        else len(header).to_bytes(4, "little")
    )
    return b"\x93NUMPY" + version + length + header.encode("latin1") + draw(st.binary(max_size=256))


@FAST
@given(raw=forged_headers(), as_member=st.booleans())
def test_forged_headers_give_data_errors_or_matching_float_arrays(
    raw: bytes, as_member: bool
) -> None:
    try:
        if as_member:
            out = read_npz(_zip_member("mel.npy", raw), "x.npz", LIMITS, AUDIO_KEYS)["mel"]
        else:
            out = read_npy(raw, "x.npy", LIMITS)
    except DataError:
        return
    assert out.dtype.kind == "f" and out.size <= LIMITS.max_elements


def _zip_member(name: str, payload: bytes) -> bytes:
    import io
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr(name, payload)
    return buffer.getvalue()


def test_an_empty_shape_with_huge_dimensions_is_a_data_error() -> None:
    """Found by the forged-header property: zero elements, other dimensions past numpy's index."""
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (0, 688, 36273, 46198494773), }"
    raw = b"\x93NUMPY\x01\x00" + len(header + "\n").to_bytes(2, "little") + header.encode() + b"\n"
    try:
        read_npy(raw, "forged.npy", LIMITS)
    except DataError as exc:
        assert "forged.npy" in str(exc) and "nonzero dimensions" in str(exc)
    else:
        raise AssertionError("a forged empty shape was accepted")
    empty = read_npy(npy_bytes(np.zeros((0, 25), np.float32)), "empty.npy", LIMITS)
    assert empty.shape == (0, 25)
