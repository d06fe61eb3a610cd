"""What this device computes natively, and the precision that training and sampling run in.

One vocabulary serves ``training.precision`` and ``sampling.precision``: ``float32``,
``bfloat16``, ``float16`` or ``auto``. A reduced precision runs as autocast; it is offered only
where the device computes it natively, because an emulated one is far slower than float32
(docs/model.md) and oneDNN refuses bfloat16 convolutions outright on CPUs without AVX-512 or
AVX-NE-CONVERT.

- CUDA: bfloat16 from compute capability 8.0 (Ampere), float16 on every supported card.
- MPS: float16.
- CPU: bfloat16 only with the ``avx512_bf16``, ``amx_bf16`` or ``avx_ne_convert`` flags;
  float16 only with ``amx_fp16``.

``auto`` picks the fastest accurate path among the native ones, measured: bfloat16 (float32's
range, no loss scaling), then float16, each only where a short probe on this device shows it
faster than float32 (``device_probe.py``: native is not fast everywhere; an AMD EPYC with
``avx512_bf16`` sampled 1.6 times slower in bfloat16), else float32. The probe is cached per
machine, device and torch version. An explicit native request is honoured as asked, measured or
not. An explicit request the device cannot honour
is a :class:`ConfigError` naming the key, what this device supports and why. The probe runs once
per device type and is cached; :func:`capabilities` is what tests monkeypatch.
"""

from __future__ import annotations

import contextlib
import functools
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import torch

from cc_motiongen.config import Precision
from cc_motiongen.errors import ConfigError

PRECISIONS: tuple[str, ...] = get_args(Precision)
DTYPES: dict[str, torch.dtype] = {
    "float32": torch.float32,
    "bfloat16": torch.bfloat16,
    "float16": torch.float16,
}
# Fastest accurate first: bfloat16 keeps float32's exponent range, float16 may need loss scaling.
AUTO_ORDER = ("bfloat16", "float16")
CPU_BF16_FLAGS = ("avx512_bf16", "amx_bf16", "avx_ne_convert")
CPU_FP16_FLAGS = ("amx_fp16",)
CUDA_BF16_MAJOR = 8
CPUINFO = Path("/proc/cpuinfo")


@dataclass(frozen=True)
class Capabilities:
    """What one device type computes natively; ``reasons`` says why, per reduced dtype."""

    device_type: str
    name: str
    native: tuple[str, ...]
    reasons: dict[str, str]

    def supports(self, precision: str) -> bool:
        return precision == "float32" or precision in self.native

    def describe(self) -> str:
        """One line for benchmarks and errors: the device and what it computes natively."""
        native = ", ".join(("float32", *self.native))
        return f"{self.device_type} ({self.name}): native {native}"


def resolve_device(device: str) -> str:
    """``auto`` -> cuda, then mps, then cpu; explicit choices are returned unchanged."""
    if device != "auto":
        return device
    if torch.cuda.is_available():
        return "cuda"
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        return "mps"
    return "cpu"


@functools.cache
def capabilities(device_type: str) -> Capabilities:
    """Probe ``device_type`` (cpu, cuda, mps) once."""
    if device_type == "cuda":
        return _cuda_capabilities()
    if device_type == "mps":
        return Capabilities(
            "mps",
            "Apple GPU",
            ("float16",),
            {"float16": "MPS computes float16", "bfloat16": "autocast on MPS uses float16"},
        )
    if device_type == "cpu":
        return _cpu_capabilities(cpu_flags(), cpu_name())
    raise ConfigError(
        "unknown device type", key="device", expected="cpu, cuda or mps", found=device_type
    )


def _cuda_capabilities() -> Capabilities:
    major, minor = torch.cuda.get_device_capability()
    sm = f"sm{major}{minor}"
    bf16 = major >= CUDA_BF16_MAJOR
    reasons = {
        "bfloat16": f"{sm} {'has' if bf16 else 'lacks'} bfloat16 tensor cores (from sm80)",
        "float16": f"{sm} computes float16 natively",
    }
    native = ("bfloat16", "float16") if bf16 else ("float16",)
    return Capabilities("cuda", torch.cuda.get_device_name(), native, reasons)


def _cpu_capabilities(flags: frozenset[str], name: str) -> Capabilities:
    """Native reduced precisions of a CPU with these ``/proc/cpuinfo`` flags."""
    native: list[str] = []
    reasons: dict[str, str] = {}
    for dtype, needed in (("bfloat16", CPU_BF16_FLAGS), ("float16", CPU_FP16_FLAGS)):
        present = sorted(flags.intersection(needed))
        if present:
            native.append(dtype)
            reasons[dtype] = f"this CPU has {', '.join(present)}"
        else:
            reasons[dtype] = (
                f"this CPU has none of {', '.join(needed)}: {dtype} would be emulated, "
                "far slower than float32"
            )
    return Capabilities("cpu", name, tuple(native), reasons)


@functools.cache
def _cpuinfo(*keys: str) -> str | None:
    """The value of the first ``/proc/cpuinfo`` line starting with one of ``keys`` (Linux)."""
    if CPUINFO.is_file():
        for line in CPUINFO.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith(keys):
                return line.split(":", 1)[1].strip()
    return None


@functools.cache
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (Linux ``/proc/cpuinfo``; torch's own probes elsewhere)."""
    flags = _cpuinfo("flags", "Features")
    if flags is not None:
        return frozenset(flags.split())
    probes = {
        "avx512_bf16": getattr(torch.cpu, "_is_avx512_bf16_supported", None),
        "amx_bf16": getattr(torch.cpu, "_is_amx_tile_supported", None),
        "amx_fp16": getattr(torch.cpu, "_is_amx_fp16_supported", None),
    }
    return frozenset(flag for flag, probe in probes.items() if probe is not None and probe())


@functools.cache
def cpu_name() -> str:
    """The CPU's model name, for benchmarks and messages."""
    return _cpuinfo("model name") or platform.processor() or platform.machine() or "unknown CPU"


def probe_device_name(caps: Capabilities) -> str:
    """The device as the precision probe's records are keyed: what it is, what it computes
    natively and why (a CUDA card's compute capability is in its reasons), and the ISA."""
    why = "; ".join(caps.reasons[p] for p in caps.native)
    return f"{caps.describe()} [{why}] {platform.machine()}"


def resolve_precision(requested: str, device_type: str, key: str) -> torch.dtype:
    """The dtype that ``requested`` means on ``device_type``; float32 means no autocast.

    ``key`` is the setting the request came from (``training.precision``, ``sampling.precision``),
    named in the error when the device cannot honour it.
    """
    if requested not in PRECISIONS:
        raise ConfigError(
            "unknown precision", key=key, expected=" | ".join(PRECISIONS), found=requested
        )
    caps = capabilities(device_type)
    if requested == "auto":  # measured: native is not always faster (device_probe.py)
        from cc_motiongen.device_probe import auto_precision

        native = tuple(p for p in AUTO_ORDER if p in caps.native)
        return DTYPES[auto_precision(device_type, probe_device_name(caps), native)]
    if not caps.supports(requested):
        raise ConfigError(
            f"{requested} is not native on this device: {caps.reasons[requested]}",
            key=key,
            expected=f"one of {', '.join(('float32', *caps.native, 'auto'))} ({caps.describe()})",
            found=requested,
        )
    return DTYPES[requested]


def autocast(dtype: torch.dtype, device_type: str) -> contextlib.AbstractContextManager[None]:
    """Autocast to ``dtype`` on ``device_type``; float32 disables it (full precision)."""
    if dtype == torch.float32:
        return torch.autocast(device_type, enabled=False)
    return torch.autocast(device_type, dtype=dtype)


def precision_context(
    precision: torch.dtype | None, like: torch.Tensor | None
) -> contextlib.AbstractContextManager[None]:
    """Autocast to ``precision`` on the device of ``like`` (CPU when None); None leaves the
    caller's setting (the sampler's per-forward autocast, given a resolved dtype)."""
    if precision is None:
        return contextlib.nullcontext()
    return autocast(precision, "cpu" if like is None else like.device.type)
