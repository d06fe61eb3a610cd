"""The real data folder the tests read: ``../shared/data`` beside the repository (music, loops,
mocap, mocap-dance; its README says what each holds). One definition for every test folder."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO / ".." / "shared" / "data").resolve()


def shared_data(sub: str) -> Path:
    """A folder of ../shared/data, or skip (with the reason) when it is absent."""
    path = SHARED_DATA / sub
    if not path.is_dir():
        pytest.skip(f"real data folder {path} is absent")
    return path
