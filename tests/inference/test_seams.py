"""Seams that need no repair: phrases that each pass the checks make a song that passes as
stitched (``inference.song.stitch``), with the real checker and the bundled model's projection.

The fixture is the seam the bundled model drew on built-in music at 137 and 143 bpm: each
phrase's phase runs at the tempo over its own frames (its least-squares rate 2 % slow, where the
per-phrase projection leaves a slow one) but stalls at its ends, where its own slope hardly
looks and the song's looks as at any other frame. Stitched by concatenation and the projection
without the song's tempo, the song failed ``phase_rate`` and was refined at its seams.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from inference_fixtures import FPS, TEMPO, good_motion

import cc_motiongen
from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import time_derivative
from cc_motiongen.data.latents import angular_velocity
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.inference.song import stitch
from cc_motiongen.model.projection import ContractProjection
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import SanityChecker

PHRASE = 200  # frames of each of the three phrases
HEAD, TAIL = 10, 4  # frames a phrase's phase stalls at its start (after the seam) and its end
STALL = 0.05  # the stalled steps, as a fraction of the tempo's


@pytest.fixture(scope="module")
def projection() -> ContractProjection:
    path = Path(cc_motiongen.__file__).parent / "assets" / "model" / "normalizer.json"
    norm = Normalizer.load(path)
    return ContractProjection(SanityConfig(), norm.motion_mean, norm.motion_std)


def slope(phase_steps: np.ndarray) -> float:
    """Least-squares slope (per frame) of the phase that takes ``phase_steps``."""
    u = np.concatenate([[0.0], np.cumsum(phase_steps)])
    tc = np.arange(len(u)) - (len(u) - 1) / 2
    return float(((u - u.mean()) * tc).sum() / (tc * tc).sum())


def stalling_pieces(count: int = 3) -> list[np.ndarray]:
    """``count`` phrases of one coherent dance whose phase stalls at every phrase's ends and
    runs at 0.98 x the tempo's rate by each phrase's own least-squares slope."""
    profile = np.ones(PHRASE)  # step into each frame of a phrase, relative to the tempo's
    profile[:HEAD] = profile[-TAIL:] = STALL
    profile *= 0.98 / slope(profile[1:])
    steps = np.tile(profile, count) * TEMPO / 60.0 / FPS
    motion = good_motion(count * PHRASE, seed=3)
    motion[:, MotionDim.PHASE] = np.mod(0.25 + np.cumsum(steps) - steps[0], 1.0)
    pieces = [motion[i * PHRASE : (i + 1) * PHRASE].copy() for i in range(count)]
    for piece in pieces:  # each drawn alone: its derivatives are its own frames'
        piece[:, MotionDim.VELOCITY] = time_derivative(piece[:, MotionDim.POSITION], FPS)
        piece[:, MotionDim.ACCELERATION] = time_derivative(piece[:, MotionDim.VELOCITY], FPS)
        piece[:, MotionDim.ANGULAR_VELOCITY] = angular_velocity(piece[:, MotionDim.QUATERNION], FPS)
    return pieces


def test_every_phrase_of_the_fixture_passes_alone() -> None:
    checker = SanityChecker(SanityConfig())
    for piece in stalling_pieces():
        report = checker.check_batch(piece[None], FPS, TEMPO)[0]
        assert report.passed, report.summary()


def test_the_fixture_failed_as_stitched_before(projection: ContractProjection) -> None:
    """The earlier stitch: concatenated, projected without the song's tempo."""
    pieces = stalling_pieces()
    song = stitch(pieces, 3 * PHRASE, projection, FPS, tempo=None)
    report = SanityChecker(SanityConfig()).check_batch(song[None], FPS, TEMPO)[0]
    assert [c.name for c in report.checks if c.passed is False] == ["phase_rate"]


def test_the_stitched_song_passes_without_refinement(projection: ContractProjection) -> None:
    pieces = stalling_pieces()
    song = stitch(pieces, 3 * PHRASE, projection, FPS, TEMPO)
    assert song.shape == (3 * PHRASE, MotionDim.CHANNELS) and song.dtype == np.float32
    report = SanityChecker(SanityConfig()).check_batch(song[None], FPS, TEMPO)[0]
    assert report.passed, report.summary()
    # the dance is the phrases' own: the root's orientation and path within 1 degree and 2 cm
    # (where the seams' one-sided derivatives are made one song's)
    drawn = np.concatenate(pieces)
    dots = np.abs(np.sum(song[:, MotionDim.QUATERNION] * drawn[:, MotionDim.QUATERNION], axis=1))
    assert np.degrees(2 * np.arccos(np.clip(dots.min(), 0.0, 1.0))) < 1.0
    assert np.abs(song[:, MotionDim.POSITION] - drawn[:, MotionDim.POSITION]).max() < 0.02


def test_without_the_projection_the_pieces_are_kept_as_drawn() -> None:
    pieces = stalling_pieces()
    song = stitch(pieces, 3 * PHRASE - 5, None, FPS, TEMPO)
    np.testing.assert_array_equal(song, np.concatenate(pieces)[: 3 * PHRASE - 5])
