"""Shared fixtures of the render tests: one encoded CMU phrase and its decoding (module-cached)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"


@lru_cache(maxsize=1)
def cmu_phrase() -> np.ndarray:
    from cc_motiongen.config import Settings
    from cc_motiongen.data.bvh import parse_bvh
    from cc_motiongen.data.mocap import encode_take

    take = parse_bvh(MOCAP / "131_03.bvh")
    return encode_take(take, fps=30.0, audio=Settings().audio)[1].motion


@pytest.fixture(scope="session")
def cmu_latent() -> np.ndarray:
    if not (MOCAP / "131_03.bvh").is_file():
        pytest.skip(f"the CMU takes are not at {MOCAP}")
    return cmu_phrase()


@pytest.fixture(scope="session")
def cmu_decoded(cmu_latent: np.ndarray):  # type: ignore[no-untyped-def]
    from cc_motiongen.render.decode import decode_motion

    return decode_motion(cmu_latent, 30.0, exclude=("131_03",))  # its own take left out
