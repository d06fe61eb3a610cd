"""Capture re-timed to music: a piecewise-linear time warp that puts kinematic beats on beats.

A take's kinematic beats (the local minima of its mean joint speed, ``mocap.kinematic_beats``)
are where a viewer sees its beat. To dance a take to another recording, the take is played
through a monotone time warp ``w``: output time ``u`` (the song's clock, less the pairing
offset) shows the take at ``w(u)``. The warp's knots pair the take's kinematic beats, in order,
with beats of the song: the first with the song beat nearest it, and each next one as many song
beats further as its interval is long in song beats (rounded, at least one) when the stretch
that asks for stays within ``STRETCH``; a beat that would need more is passed over (it falls
where the warp puts it), so the motion is never sped up or slowed down by more than that.

Between knots the warp is smooth, and its rate ``w'`` is stationary at every knot: a speed
minimum of the take (``s' = 0``) stays a minimum of the warped speed ``s(w(u)) w'(u)`` exactly
where it was, which a piecewise-linear warp would move (its rate jumps at the knot). On the
interval ``[u_k, u_k + L]`` with ``x = (u - u_k) / L`` the rate is
``c_k + (c_{k+1} - c_k) (3x^2 - 2x^3) + b_k sin^2(pi x)``, with the knot rates
``c_k`` the mean of the two adjacent intervals' stretches and ``b_k`` fixing the interval's
take length; outside the knots it is constant. So every kinematic beat of the take lands on a
beat of the song, and the motion's speed changes by the ratio of the beat intervals (Kim et
al., "Rhythmic motion synthesis based on motion beat analysis", SIGGRAPH 2003, warp motion beats
to music beats in the same way).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cc_motiongen.errors import DataError

STRETCH = (0.85, 1.18)  # take s per song s; 1.25 broke the jerk bound (131_02 on a loop: 338)


@dataclass(frozen=True)
class BeatWarp:
    """A smooth monotone map from output time to take time (seconds), knot to knot."""

    output: np.ndarray  # (K,) increasing knot times on the output clock
    take: np.ndarray  # (K,) increasing knot times on the take's clock
    rate: np.ndarray  # (K,) the warp's rate at each knot (take seconds per output second)

    def take_time(self, u: np.ndarray) -> np.ndarray:
        """``w(u)``: the take time shown at output times ``u``."""
        u = np.asarray(u, dtype=np.float64)
        k = np.clip(np.searchsorted(self.output, u, side="right") - 1, 0, self.output.size - 2)
        length = self.output[k + 1] - self.output[k]
        x = np.clip((u - self.output[k]) / length, 0.0, 1.0)
        c0, c1 = self.rate[k], self.rate[k + 1]
        bump = 2.0 * (self.take[k + 1] - self.take[k]) / length - c0 - c1
        inside = self.take[k] + length * (
            c0 * x
            + (c1 - c0) * (x**3 - 0.5 * x**4)
            + bump * (0.5 * x - np.sin(2 * np.pi * x) / (4 * np.pi))
        )
        before = self.take[0] + (u - self.output[0]) * self.rate[0]
        after = self.take[-1] + (u - self.output[-1]) * self.rate[-1]
        return np.where(u < self.output[0], before, np.where(u > self.output[-1], after, inside))

    def output_time(self, t: float) -> float:
        """``w^-1(t)``: the output time at which take time ``t`` is shown (bisection)."""
        low = float(self.output[0] + min(0.0, (t - self.take[0]) / self.rate[0]))
        high = float(self.output[-1] + max(0.0, (t - self.take[-1]) / self.rate[-1]))
        for _ in range(60):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if self.take_time(np.array(mid)) < t else (low, mid)
        return 0.5 * (low + high)


def beat_warp(take_beats: np.ndarray, song_beats: np.ndarray) -> BeatWarp:
    """The warp that sends the take's kinematic beats onto the song's beats (module docstring).

    Both lists are seconds on the take's clock before warping (song beats less the offset).
    """
    take_beats = np.sort(np.asarray(take_beats, dtype=np.float64))
    song_beats = np.sort(np.asarray(song_beats, dtype=np.float64))
    if take_beats.size < 2 or song_beats.size < 2:
        raise DataError(
            "re-timing needs two kinematic beats and two music beats",
            key="beats",
            expected=">= 2 each",
            found=f"{take_beats.size} kinematic, {song_beats.size} music",
        )
    period = float(np.median(np.diff(song_beats)))
    first = int(np.argmin(np.abs(song_beats - take_beats[0])))
    take_knots, song_knots = [0], [first]
    for j in range(1, take_beats.size):
        gap = take_beats[j] - take_beats[take_knots[-1]]
        steps = max(round(gap / period), 1)
        target = song_knots[-1] + steps
        if target >= song_beats.size:
            break
        stretch = gap / (song_beats[target] - song_beats[song_knots[-1]])
        if STRETCH[0] <= stretch <= STRETCH[1]:  # else this beat is passed over, not forced
            take_knots.append(j)
            song_knots.append(target)
    if len(take_knots) < 2:
        raise DataError(
            "no two kinematic beats of the take fit the song's beats",
            key="beats",
            expected=f">= 2 knots with stretch in {STRETCH}",
            found=len(take_knots),
        )
    output, take = song_beats[song_knots], take_beats[take_knots]
    stretch = np.diff(take) / np.diff(output)  # (K - 1,) per interval
    rate = np.minimum(
        np.concatenate([stretch[:1], stretch]), np.concatenate([stretch, stretch[-1:]])
    )
    return BeatWarp(output=output, take=take, rate=rate)
