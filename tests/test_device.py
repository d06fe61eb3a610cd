"""Device capabilities and precision: what is native where, auto, and refusals that teach."""

from __future__ import annotations

import pytest
import torch

from cc_motiongen import device
from cc_motiongen.device import (
    Capabilities,
    autocast,
    capabilities,
    resolve_device,
    resolve_precision,
)
from cc_motiongen.errors import ConfigError

AVX2_ONLY = frozenset({"sse4_2", "avx", "avx2", "fma"})
AVX512_NO_BF16 = AVX2_ONLY | {"avx512f", "avx512bw", "avx512vl", "avx512dq"}
SAPPHIRE_RAPIDS = AVX512_NO_BF16 | {"avx512_bf16", "amx_tile", "amx_bf16", "amx_int8"}
GRANITE_RAPIDS = SAPPHIRE_RAPIDS | {"amx_fp16"}


def _cpu(flags: frozenset[str]) -> Capabilities:
    return device._cpu_capabilities(flags, "test CPU")


@pytest.fixture
def cpu_with(monkeypatch: pytest.MonkeyPatch):
    """Make the CPU probe answer as a CPU with the given flags would."""

    def install(flags: frozenset[str]) -> Capabilities:
        caps = _cpu(flags)
        monkeypatch.setattr(device, "capabilities", lambda kind: caps)
        return caps

    return install


@pytest.mark.parametrize(
    ("flags", "native"),
    [
        (AVX2_ONLY, ()),
        (AVX512_NO_BF16, ()),  # bfloat16 is emulated there too
        (AVX2_ONLY | {"avx_ne_convert"}, ("bfloat16",)),
        (SAPPHIRE_RAPIDS, ("bfloat16",)),
        (GRANITE_RAPIDS, ("bfloat16", "float16")),
    ],
)
def test_cpu_native_precisions_follow_the_flags(flags: frozenset[str], native: tuple) -> None:
    assert _cpu(flags).native == native


def test_auto_never_picks_an_emulated_precision(cpu_with) -> None:
    cpu_with(AVX2_ONLY)
    assert resolve_precision("auto", "cpu", "sampling.precision") == torch.float32
    cpu_with(AVX512_NO_BF16)
    assert resolve_precision("auto", "cpu", "training.precision") == torch.float32
    # where one is native, auto measures it first: tests/test_device_probe.py


def test_an_explicit_precision_the_device_lacks_is_a_config_error_naming_key_and_reason(
    cpu_with,
) -> None:
    cpu_with(AVX2_ONLY)
    with pytest.raises(ConfigError) as err:
        resolve_precision("bfloat16", "cpu", "sampling.precision")
    text = str(err.value)
    assert err.value.key == "sampling.precision"
    assert "avx512_bf16" in text and "emulated" in text  # why
    assert "float32" in text and "auto" in text  # what this device supports
    assert "bfloat16" in text  # what was found
    with pytest.raises(ConfigError, match="amx_fp16"):
        resolve_precision("float16", "cpu", "training.precision")


def test_float32_is_always_honoured_and_unknown_names_are_refused(cpu_with) -> None:
    cpu_with(AVX2_ONLY)
    assert resolve_precision("float32", "cpu", "sampling.precision") == torch.float32
    with pytest.raises(ConfigError, match="unknown precision"):
        resolve_precision("bf16", "cpu", "sampling.precision")


def test_the_real_probe_describes_this_machine() -> None:
    caps = capabilities("cpu")
    assert caps.device_type == "cpu" and caps.name
    assert set(caps.reasons) == {"bfloat16", "float16"}
    assert caps.describe().startswith("cpu (") and "float32" in caps.describe()
    assert capabilities("cpu") is caps  # probed once


def test_autocast_float32_runs_full_precision_even_inside_an_outer_autocast() -> None:
    a = torch.randn(8, 8)
    with torch.autocast("cpu", dtype=torch.bfloat16), autocast(torch.float32, "cpu"):
        assert (a @ a).dtype == torch.float32


def test_device_resolution(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_device("cpu") == "cpu"
    assert resolve_device("cuda") == "cuda"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu"
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: True)
    assert resolve_device("auto") == "mps"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda"


def test_a_sampler_asked_for_a_precision_the_cpu_lacks_refuses_before_sampling(cpu_with) -> None:
    from cc_motiongen.checkpoint.exported import load_model
    from cc_motiongen.config import load_settings
    from cc_motiongen.inference.generation import resolve_model
    from cc_motiongen.inference.sampler import SpeculativeSampler

    cpu_with(AVX2_ONLY)
    loaded = load_model(resolve_model(None), device="cpu")
    settings = load_settings(sampling={"precision": "bfloat16"})
    with pytest.raises(ConfigError) as err:
        SpeculativeSampler.from_model(loaded, settings)
    assert err.value.key == "sampling.precision" and "emulated" in str(err.value)
    cpu_with(SAPPHIRE_RAPIDS)  # the same request where it is native
    sampler = SpeculativeSampler.from_model(loaded, settings)
    assert sampler.precision == torch.bfloat16
