"""``precision: auto`` measured: a reduced precision only where it is faster than float32 here.

Native is not fast: on an AMD EPYC with ``avx512_bf16`` the denoiser sampled 1.6 times slower
under bfloat16 autocast than in float32 (the casts around the norms and activations cost more
than the narrower arithmetic saves at this model's sizes). So ``auto`` times the kind of work it
would speed up: :class:`ProbeBlock`, the denoiser's layers (a residual block and self-attention)
at one typical size (:data:`CONV_SHAPE`), forward, in float32 and under autocast to each native
reduced precision, interleaved, the best of :data:`REPEATS` each after a warm-up (tens of ms in
all on a CPU). A reduced precision is chosen when its time is at most ``1 - MIN_GAIN`` of
float32's (a probe's noise must not buy a precision loss for nothing); the first such in
``AUTO_ORDER`` order wins, else float32.

The result is cached per machine, device and torch version (:func:`probe_key`) in a small JSON
file under the user's cache folder (``platformdirs.user_cache_dir``; :func:`cache_file`),
written atomically. A cache file that cannot be read as such a record (not JSON, another
shape) is ignored with a warning naming it and rewritten with a fresh measurement; one that
cannot be written costs a warning and a probe in each process (the measurement is still used).
This module imports torch and ``atomic`` only: ``device`` hands it the device's description.
"""

from __future__ import annotations

import functools
import json
import logging
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from cc_motiongen.atomic import write_atomic

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
CACHE_NAME = "precision-probe.json"
CONV_SHAPE = (16, 64, 128)  # (rows, channels, frames): a mid-level block of a phrase's batch
KERNEL = 3
HEADS = 4
GROUPS = 8
REPEATS = 7
MIN_GAIN = 0.1  # a reduced precision must save at least this fraction of float32's time

# (device type, precisions) -> seconds of the probe's workload per precision
Timing = Callable[[str, Sequence[str]], dict[str, float]]


@dataclass(frozen=True)
class ProbeRecord:
    """One device's measurement: seconds of the workload per precision, and the choice."""

    key: str
    seconds: dict[str, float]
    choice: str


def cache_file() -> Path:
    """Where the probe's records are kept: ``<user cache dir>/cc-motiongen/<CACHE_NAME>``."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("cc-motiongen")) / CACHE_NAME


def probe_key(device_type: str, device: str) -> str:
    """The machine, the device (``device``: what it is and computes natively, as
    ``device.probe_device_name`` says) and the torch version the measurement holds for."""
    return f"{platform.node()} | {device_type} | {device} | torch {torch.__version__}"


def choose(seconds: dict[str, float], candidates: Sequence[str]) -> str:
    """The first of ``candidates`` at most ``1 - MIN_GAIN`` of float32's time, else float32."""
    base = seconds["float32"]
    return next((p for p in candidates if seconds[p] <= (1.0 - MIN_GAIN) * base), "float32")


def _sync(device_type: str) -> None:
    if device_type == "cuda":
        torch.cuda.synchronize()


class ProbeBlock(torch.nn.Module):
    """The denoiser's kinds of layer at one typical width, in its channels-last ``(B, C, 1, T)``
    layout: GroupNorm-SiLU-conv twice with a skip (a residual block), then pre-norm self-attention
    over time (1x1 projections, fused SDPA). Autocast's cost is in the casts around the norms
    and activations as much as in the convolutions, so the probe has all of them."""

    def __init__(self, channels: int, heads: int, groups: int) -> None:
        super().__init__()
        conv = functools.partial(torch.nn.Conv2d, kernel_size=(1, KERNEL), padding=(0, KERNEL // 2))
        self.heads = heads
        self.norm1, self.norm2, self.norm3 = (torch.nn.GroupNorm(groups, channels) for _ in "123")
        self.conv1, self.conv2 = conv(channels, channels), conv(channels, channels)
        self.qkv = torch.nn.Conv2d(channels, 3 * channels, 1)
        self.proj = torch.nn.Conv2d(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        silu = torch.nn.functional.silu
        h = x + self.conv2(silu(self.norm2(self.conv1(silu(self.norm1(x))))))
        b, c, _, t = h.shape
        qkv = self.qkv(self.norm3(h)).reshape(b, 3, self.heads, c // self.heads, t)
        q, k, v = qkv.transpose(-1, -2).unbind(1)  # (B, heads, T, d)
        out = torch.nn.functional.scaled_dot_product_attention(q, k, v)
        return h + self.proj(out.transpose(-1, -2).reshape(b, c, 1, t))


def measure_all(device_type: str, precisions: Sequence[str]) -> dict[str, float]:
    """Seconds of the probe's forward per precision on ``device_type`` (float32: no autocast):
    the precisions in turn, :data:`REPEATS` rounds after a warm-up round, the best of each
    (interleaved, so a burst of another process's load falls on every precision alike)."""
    generator = torch.Generator().manual_seed(0)
    rows, channels, frames = CONV_SHAPE
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        block = ProbeBlock(channels, HEADS, GROUPS).to(device_type)
    for param in block.parameters():  # the convolutions' weights channels-last, as the input
        if param.ndim == 4:
            param.data = param.data.contiguous(memory_format=torch.channels_last)
    x = torch.randn(rows, channels, 1, frames, generator=generator)
    x = x.to(device_type, memory_format=torch.channels_last)

    def once(precision: str) -> float:
        dtype = getattr(torch, precision)
        cast = torch.autocast(device_type, dtype=dtype, enabled=precision != "float32")
        _sync(device_type)
        start = time.perf_counter()
        with torch.no_grad(), cast:
            block(x)
        _sync(device_type)
        return time.perf_counter() - start

    best = {p: float("inf") for p in precisions}
    for round_ in range(REPEATS + 1):
        for p in precisions:
            took = once(p)
            if round_:  # round 0 warms up: kernels chosen, caches filled
                best[p] = min(best[p], took)
    return best


def probe(
    device_type: str, device: str, candidates: Sequence[str], timing: Timing | None = None
) -> ProbeRecord:
    """A fresh measurement of float32 and ``candidates`` on ``device_type`` (with ``timing``,
    default :func:`measure_all`), and the choice."""
    seconds = (timing or measure_all)(device_type, ("float32", *candidates))
    return ProbeRecord(probe_key(device_type, device), seconds, choose(seconds, candidates))


def read_records(path: Path) -> dict[str, dict[str, Any]]:
    """The records of the cache file (empty when absent); a damaged one: a warning, empty."""
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        records = doc["records"] if doc.get("schema_version") == SCHEMA_VERSION else None
        if not isinstance(records, dict):
            raise ValueError(f"expected schema_version {SCHEMA_VERSION} and a records object")
        return records
    except (OSError, UnicodeDecodeError, ValueError, KeyError, AttributeError, TypeError) as exc:
        log.warning("ignoring the precision probe cache %s (it will be rewritten): %s", path, exc)
        return {}


def cached_record(record: dict[str, Any] | None, candidates: Sequence[str]) -> ProbeRecord | None:
    """A stored record as a :class:`ProbeRecord` when it measured every candidate, else None."""
    if not isinstance(record, dict):
        return None
    seconds = record.get("seconds")
    if not isinstance(seconds, dict) or not {"float32", *candidates} <= set(seconds):
        return None
    if not all(isinstance(v, int | float) and v > 0 for v in seconds.values()):
        return None
    values = {k: float(v) for k, v in seconds.items()}
    return ProbeRecord(str(record.get("key")), values, choose(values, candidates))


def measured_choice(
    device_type: str,
    device: str,
    candidates: Sequence[str],
    timing: Timing | None = None,
    path: Path | None = None,
) -> ProbeRecord:
    """The cached record of this machine's device (measured and stored when there is none)."""
    path = cache_file() if path is None else path
    key = probe_key(device_type, device)
    records = read_records(path)
    found = cached_record(records.get(key), candidates)
    if found is not None:
        return found
    record = probe(device_type, device, candidates, timing)
    records[key] = asdict(record)
    doc = {"schema_version": SCHEMA_VERSION, "records": records}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode("utf-8"))
    except OSError as exc:
        log.warning(
            "the precision probe cache %s cannot be written (%s); measured again "
            "by the next process",
            path,
            exc,
        )
    return record


@functools.cache
def auto_precision(device_type: str, device: str, candidates: tuple[str, ...]) -> str:
    """``auto`` on ``device_type`` among its native ``candidates``: measured once per process
    (and cached across processes); no candidate, no probe: float32."""
    if not candidates:
        return "float32"
    return measured_choice(device_type, device, candidates).choice
