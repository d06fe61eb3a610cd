"""Hostile-file-safe readers of ``.npy`` and ``.npz`` bytes.

Files come from disks and buckets we do not control, so nothing is allocated from a claim a file
makes before that claim has been checked:

* the ``.npy`` header is parsed with :mod:`numpy.lib.format` (versions 1.0 and 2.0, bounded header
  size); the dtype must be float16/32/64 (no object, structured or string dtypes, hence no
  pickle), the shape product must stay under ``max_elements`` and the bytes that follow the header
  must be exactly ``prod(shape) * itemsize``;
* an ``.npz`` is opened as a zip: members must be ``<key>.npy`` for known keys, unencrypted,
  stored or deflated, each listed once, and their declared uncompressed sizes must sum to at most
  ``max_bytes`` (zipfile never inflates a member past its declared size, so the bomb is defused
  before it goes off);
* arrays are then read with ``numpy.frombuffer`` from exactly the checked bytes; ``allow_pickle``
  is never involved.

Every failure is a :class:`~cc_motiongen.errors.DataError` naming the file and the key.
"""

from __future__ import annotations

import io
import math
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal

import numpy as np
from numpy.lib import format as npy_format

from cc_motiongen.errors import DataError

FLOAT_KINDS = (np.float16, np.float32, np.float64)
FLOAT_NAMES = "float16/32/64"
MAX_HEADER_BYTES = 10_000  # numpy's own default bound on header length
_ZIP_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
# What malformed bytes make zipfile / numpy.lib.format / zlib raise; all become DataError.
_PARSE_ERRORS = (
    ValueError,
    TypeError,
    SyntaxError,
    EOFError,
    OverflowError,
    KeyError,
    IndexError,
    NotImplementedError,
    RuntimeError,
    struct.error,
    tokenize.TokenError,  # numpy's header filter tokenises malformed headers
    zlib.error,
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    UnicodeDecodeError,
    RecursionError,
)


@dataclass(frozen=True)
class ArrayLimits:
    """Bounds checked before any allocation: elements per array, bytes per file/archive."""

    max_elements: int
    max_bytes: int


@dataclass(frozen=True)
class ArrayHeader:
    shape: tuple[int, ...]
    fortran_order: bool
    dtype: np.dtype

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def read_header(
    fp: IO[bytes], file: str | Path, key: str | None, limits: ArrayLimits
) -> ArrayHeader:
    """Parse and check an ``.npy`` header from ``fp``, leaving it positioned at the data."""
    try:
        version = npy_format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = npy_format.read_array_header_1_0(fp, MAX_HEADER_BYTES)
        elif version == (2, 0):
            shape, fortran, dtype = npy_format.read_array_header_2_0(fp, MAX_HEADER_BYTES)
        else:
            raise DataError(
                "unsupported .npy format version",
                file=file,
                key=key,
                expected="1.0 or 2.0",
                found=version,
            )
    except DataError:
        raise
    except _PARSE_ERRORS as exc:
        raise DataError(f"cannot read the .npy header: {exc}", file=file, key=key) from exc
    header = ArrayHeader(tuple(shape), bool(fortran), dtype)
    _check_header(header, file, key, limits)
    return header


def _check_header(
    header: ArrayHeader, file: str | Path, key: str | None, limits: ArrayLimits
) -> None:
    dtype = header.dtype
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise DataError(
            "array dtype may not hold objects or fields",
            file=file,
            key=key,
            expected=FLOAT_NAMES,
            found=str(dtype),
        )
    if dtype.type not in FLOAT_KINDS:
        raise DataError(
            "array dtype must be float", file=file, key=key, expected=FLOAT_NAMES, found=str(dtype)
        )
    if any(not isinstance(n, int) or n < 0 for n in header.shape):
        raise DataError("array shape is invalid", file=file, key=key, found=header.shape)
    # The product of the nonzero dimensions: a zero dimension makes the array empty, but numpy
    # still rejects shapes whose other dimensions overflow its index type.
    extent = math.prod(n for n in header.shape if n)
    if extent > limits.max_elements:
        raise DataError(
            "array header claims too many elements (data.max_array_elements)",
            file=file,
            key=key,
            expected=f"<= {limits.max_elements} (product of the nonzero dimensions)",
            found=f"{extent} {header.shape}",
        )


def _from_bytes(data: bytes, header: ArrayHeader, offset: int) -> np.ndarray:
    count = math.prod(header.shape)
    flat = np.frombuffer(data, dtype=header.dtype, count=count, offset=offset)
    order: Literal["C", "F"] = "F" if header.fortran_order else "C"
    # A native-order, writable copy: callers may modify what the loader returns.
    native = flat.astype(header.dtype.newbyteorder("="), copy=True)
    return native.reshape(header.shape, order=order)


def read_npy(
    raw: bytes, file: str | Path, limits: ArrayLimits, key: str | None = None
) -> np.ndarray:
    """Bytes of a ``.npy`` file -> checked float array."""
    if len(raw) > limits.max_bytes:
        raise DataError(
            "array file is too large (data.max_npz_bytes)",
            file=file,
            key=key,
            expected=f"<= {limits.max_bytes} bytes",
            found=len(raw),
        )
    fp = io.BytesIO(raw)
    header = read_header(fp, file, key, limits)
    offset = fp.tell()
    if len(raw) - offset != header.nbytes:
        raise DataError(
            "array data length does not match its header (truncated or padded file)",
            file=file,
            key=key,
            expected=f"{header.nbytes} bytes",
            found=len(raw) - offset,
        )
    return _from_bytes(raw, header, offset)


def _members(
    zf: zipfile.ZipFile, file: str | Path, allowed: Collection[str], limits: ArrayLimits
) -> dict[str, zipfile.ZipInfo]:
    members: dict[str, zipfile.ZipInfo] = {}
    total = 0
    for info in zf.infolist():
        key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
        if key not in allowed or not info.filename.endswith(".npy"):
            raise DataError(
                "unexpected member in .npz",
                file=file,
                key=info.filename,
                expected="one of " + ", ".join(sorted(allowed)),
            )
        if key in members:
            raise DataError("member listed twice in .npz", file=file, key=key)
        if info.flag_bits & 0x1 or info.compress_type not in _ZIP_METHODS:
            raise DataError(
                "member is encrypted or uses an unsupported compression",
                file=file,
                key=key,
                expected="stored or deflated",
                found=info.compress_type,
            )
        total += info.file_size
        if total > limits.max_bytes:
            raise DataError(
                ".npz members expand past the size limit (data.max_npz_bytes)",
                file=file,
                key=key,
                expected=f"<= {limits.max_bytes} bytes uncompressed",
                found=f">= {total} bytes",
            )
        members[key] = info
    return members


def _read_member(
    zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, file: str | Path, limits: ArrayLimits
) -> np.ndarray:
    with zf.open(info) as member:
        header = read_header(member, file, key, limits)
        expected = info.file_size - member.tell()
        if expected != header.nbytes:
            raise DataError(
                "array data length does not match its header",
                file=file,
                key=key,
                expected=f"{header.nbytes} bytes",
                found=expected,
            )
        data = member.read(header.nbytes)
    if len(data) != header.nbytes:
        raise DataError(
            "array data is truncated",
            file=file,
            key=key,
            expected=f"{header.nbytes} bytes",
            found=len(data),
        )
    return _from_bytes(data, header, 0)


def read_npz(
    raw: bytes, file: str | Path, limits: ArrayLimits, allowed: Collection[str]
) -> dict[str, np.ndarray]:
    """Bytes of an ``.npz`` archive -> ``{key: checked float array}``."""
    if len(raw) > limits.max_bytes:
        raise DataError(
            "archive is too large (data.max_npz_bytes)",
            file=file,
            expected=f"<= {limits.max_bytes} bytes",
            found=len(raw),
        )
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            members = _members(zf, file, allowed, limits)
            return {key: _read_member(zf, info, key, file, limits) for key, info in members.items()}
    except DataError:
        raise
    except _PARSE_ERRORS as exc:
        raise DataError(f"not a valid .npz archive: {exc}", file=file) from exc


def _shape_text(shape: tuple[int, ...]) -> str:
    dims = ["T" if k == 0 else str(n) for k, n in enumerate(shape)]
    text = "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
    return text if shape[0] < 0 else f"{text} with T = {shape[0]}"


def check_array(arr: np.ndarray, shape: tuple[int, ...], file: str, key: str) -> None:
    """A loaded array's shape (``-1`` as the first dimension: the time axis is itself
    malformed) and finiteness, with an error naming the file and key."""
    if shape[0] < 0 or arr.shape != shape:
        raise DataError(
            "array has the wrong shape",
            file=file,
            key=key,
            expected=_shape_text(shape),
            found=arr.shape,
        )
    finite = np.isfinite(arr)
    if not finite.all():
        bad = int(arr.size - np.count_nonzero(finite))
        raise DataError(
            "array has non-finite values (NaN or Inf)",
            file=file,
            key=key,
            expected="finite",
            found=f"{bad} non-finite of {arr.size}",
        )
