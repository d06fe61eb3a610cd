"""``precision: auto`` measured (device_probe.py): the decision on given timings, the cache per
machine / device / torch version, a damaged cache file, and a real probe on this CPU."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

import pytest
import torch

from cc_motiongen import device, device_probe
from cc_motiongen.device import capabilities, probe_device_name, resolve_precision
from cc_motiongen.device_probe import (
    MIN_GAIN,
    SCHEMA_VERSION,
    choose,
    measured_choice,
    probe_key,
)

SAPPHIRE_RAPIDS = frozenset({"avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"})
GRANITE_RAPIDS = SAPPHIRE_RAPIDS | {"amx_fp16"}


class FakeTiming:
    """Seconds per precision as given, counting the measurements asked for."""

    def __init__(self, seconds: dict[str, float]) -> None:
        self.seconds = seconds
        self.calls = 0

    def __call__(self, device_type: str, precisions: Sequence[str]) -> dict[str, float]:
        self.calls += 1
        return {p: self.seconds[p] for p in precisions}


@pytest.fixture
def probed(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    """A CPU with the given flags whose probe measures the given seconds; each install is a
    fresh machine, with its own (empty) cache file under tmp_path."""

    def install(flags: frozenset[str], seconds: dict[str, float]) -> FakeTiming:
        caps = device._cpu_capabilities(flags, "test CPU")
        timing = FakeTiming(seconds)
        cache = tmp_path / f"machine{len(list(tmp_path.iterdir()))}" / "probe.json"
        monkeypatch.setattr(device, "capabilities", lambda kind: caps)
        monkeypatch.setattr(device_probe, "measure_all", timing)
        monkeypatch.setattr(device_probe, "cache_file", lambda: cache)
        device_probe.auto_precision.cache_clear()
        return timing

    yield install
    device_probe.auto_precision.cache_clear()


def test_a_reduced_precision_is_chosen_only_when_measured_faster_by_the_margin() -> None:
    assert choose({"float32": 1.0, "bfloat16": 1.6}, ["bfloat16"]) == "float32"  # the EPYC case
    assert choose({"float32": 1.0, "bfloat16": 0.5}, ["bfloat16"]) == "bfloat16"
    just_faster = 1.0 - MIN_GAIN / 2  # faster, but within the probe's noise
    assert choose({"float32": 1.0, "bfloat16": just_faster}, ["bfloat16"]) == "float32"
    both = {"float32": 1.0, "bfloat16": 0.7, "float16": 0.4}
    assert choose(both, ["bfloat16", "float16"]) == "bfloat16"  # the order, then the speed
    assert choose({**both, "bfloat16": 1.2}, ["bfloat16", "float16"]) == "float16"
    assert choose({"float32": 1.0}, []) == "float32"


def test_auto_follows_the_measurement_and_an_explicit_request_is_honoured(probed) -> None:
    timing = probed(SAPPHIRE_RAPIDS, {"float32": 1.0, "bfloat16": 1.6})
    assert resolve_precision("auto", "cpu", "sampling.precision") == torch.float32
    assert resolve_precision("bfloat16", "cpu", "sampling.precision") == torch.bfloat16
    assert timing.calls == 1  # auto measured once; the explicit request measured nothing
    probed(SAPPHIRE_RAPIDS, {"float32": 1.0, "bfloat16": 0.6})  # a fresh machine, cache empty
    assert resolve_precision("auto", "cpu", "training.precision") == torch.bfloat16
    probed(GRANITE_RAPIDS, {"float32": 1.0, "bfloat16": 1.3, "float16": 0.5})
    assert resolve_precision("auto", "cpu", "sampling.precision") == torch.float16


def test_auto_without_a_native_reduced_precision_measures_nothing(probed) -> None:
    timing = probed(frozenset({"avx2"}), {"float32": 1.0, "bfloat16": 0.1})
    assert resolve_precision("auto", "cpu", "sampling.precision") == torch.float32
    assert timing.calls == 0


def test_the_record_is_kept_per_device_and_re_read(tmp_path: Path) -> None:
    path = tmp_path / "cache" / "probe.json"
    timing = FakeTiming({"float32": 1.0, "bfloat16": 0.5})
    first = measured_choice("cpu", "card A", ["bfloat16"], timing=timing, path=path)
    assert first.choice == "bfloat16" and timing.calls == 1
    again = measured_choice("cpu", "card A", ["bfloat16"], timing=timing, path=path)
    assert again == first and timing.calls == 1  # read, not measured
    other = measured_choice("cpu", "card B", ["bfloat16"], timing=timing, path=path)
    assert other.key != first.key and timing.calls == 2
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION
    assert set(doc["records"]) == {probe_key("cpu", "card A"), probe_key("cpu", "card B")}
    assert torch.__version__ in first.key
    assert not [p for p in path.parent.iterdir() if p.name != path.name]  # no temporary left


@pytest.mark.parametrize(
    "damage",
    [b"{not json", b"[1, 2]", b'{"schema_version": 1, "records": []}', b"\xff\xfe", b""],
)
def test_a_damaged_cache_is_ignored_with_a_warning_and_rewritten(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, damage: bytes
) -> None:
    path = tmp_path / "probe.json"
    path.write_bytes(damage)
    timing = FakeTiming({"float32": 1.0, "bfloat16": 2.0})
    with caplog.at_level(logging.WARNING, logger="cc_motiongen.device_probe"):
        record = measured_choice("cpu", "card", ["bfloat16"], timing=timing, path=path)
    assert record.choice == "float32" and timing.calls == 1
    assert str(path) in caplog.text and "rewritten" in caplog.text
    assert json.loads(path.read_text())["records"][record.key]["choice"] == "float32"


def test_a_real_probe_on_this_cpu_is_written_and_re_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    caps = capabilities("cpu")
    native = tuple(p for p in ("bfloat16", "float16") if p in caps.native)
    path = tmp_path / "probe.json"
    record = measured_choice("cpu", probe_device_name(caps), native, path=path)
    assert set(record.seconds) == {"float32", *native}
    assert all(0 < s < 10 for s in record.seconds.values())
    assert record.choice == choose(record.seconds, native)
    stored = json.loads(path.read_text())["records"][record.key]
    assert stored["seconds"] == record.seconds and stored["choice"] == record.choice

    def refuse(*args: object) -> dict[str, float]:
        raise AssertionError("measured again although the record is cached")

    monkeypatch.setattr(device_probe, "measure_all", refuse)
    assert measured_choice("cpu", probe_device_name(caps), native, path=path) == record
