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
from cc_motiongen.data.latents import quat_multiply
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.inference.song import crossfade, stitch
from cc_motiongen.model.contract import ContractProjection
from cc_motiongen.types import MotionDim, time_derivative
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
    # the dance is the phrases' own: the root's orientation as drawn, its path within 2 cm
    # (where the seams' one-sided derivatives are made one song's)
    drawn = np.concatenate(pieces)
    turn = song[:, MotionDim.QUATERNION] - drawn[:, MotionDim.QUATERNION]
    assert np.abs(turn).max() < 1e-5
    assert np.abs(song[:, MotionDim.POSITION] - drawn[:, MotionDim.POSITION]).max() < 0.02


def test_without_the_projection_the_pieces_are_kept_as_drawn() -> None:
    pieces = stalling_pieces()
    song = stitch(pieces, 3 * PHRASE - 5, None, FPS, TEMPO)
    np.testing.assert_array_equal(song, np.concatenate(pieces)[: 3 * PHRASE - 5])


def turned(piece: np.ndarray, degrees: float, shift_m: float) -> np.ndarray:
    """``piece`` with its root turned by ``degrees`` about the vertical and moved ``shift_m``
    along x: where a phrase drawn after held frames snaps to a pose of its own."""
    half = np.radians(degrees) / 2
    r = np.array([np.cos(half), 0.0, np.sin(half), 0.0])
    out = piece.copy()
    out[:, MotionDim.QUATERNION] = quat_multiply(r[None], piece[:, MotionDim.QUATERNION])
    out[:, 0] += shift_m
    return out


def test_a_phrase_that_snaps_at_the_seam_is_faded_in(projection: ContractProjection) -> None:
    """The next phrase turned 35 degrees and 8 cm off the previous one's own continuation: butt
    joined, the seam turns 35 degrees in a frame (above 29); faded in over 8 frames from that
    continuation, the song passes as stitched, and from the ninth frame on it is the phrase's."""
    motion = good_motion(400, seed=5)
    first, blend = motion[:200], 8
    lead = motion[200 : 200 + blend]  # the first phrase drawn on past its end
    second = turned(motion[200:], 35.0, 0.08)
    checker = SanityChecker(SanityConfig())
    butt = stitch([first, second], 400, projection, FPS, TEMPO)
    failed = [
        c.name for c in checker.check_batch(butt[None], FPS, TEMPO)[0].checks if c.passed is False
    ]
    assert "quaternion_continuity" in failed
    faded = crossfade(lead, second)
    np.testing.assert_array_equal(faded[blend:], second[blend:])
    song = stitch([first, faded], 400, projection, FPS, TEMPO)
    report = checker.check_batch(song[None], FPS, TEMPO)[0]
    assert report.passed, report.summary()


def test_the_crossfade_goes_the_short_way_round() -> None:
    """Quaternions of opposite sign are one orientation, a phase of 0.95 then 0.05 one step
    forward: the fade keeps unit quaternions near both and the phase between them."""
    lead = good_motion(8, seed=1)
    piece = lead.copy()
    piece[:, MotionDim.QUATERNION] *= -1.0
    lead[:, MotionDim.PHASE], piece[:, MotionDim.PHASE] = 0.95, 0.05
    faded = crossfade(lead, piece)
    q = faded[:, MotionDim.QUATERNION]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    dots = np.abs(np.sum(q * lead[:, MotionDim.QUATERNION], axis=1))
    assert dots.min() > 1 - 1e-6
    phase = faded[:, MotionDim.PHASE]
    assert np.all((phase >= 0.95) | (phase <= 0.05))
    assert phase[0] > 0.95 and phase[-1] < 0.05
