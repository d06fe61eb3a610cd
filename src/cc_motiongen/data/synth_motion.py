"""Motion latents of the built-in corpus, coupled to its music (docs/inputs.md).

The dancer's root travels a closed Lissajous path on the floor, parameterised by arc length, at
a speed that follows the music's RMS energy with a small lag, dips on every beat (so kinematic
beats, the minima of speed, fall on music beats), and slows to near rest at every phrase end,
which is a bar line. The root bobs down on each beat. The body turns with the path and sways
every two beats: its orientation is integrated from that angular velocity. Tension follows the
spectral centroid with its own lag; momentum (kinetic energy per kilogram, as the capture encoder
measures it: the root's translation plus the limbs') dips on the accents of the track's style,
so the body's speed dips, its kinematic beats, fall on the beats (a hit, a stop, a change of
direction); stability falls with acceleration; phase is the beat phase.

Accent styles (every one of them dips on every beat; they differ in what else they stress):
``every_beat`` (the same dip on each beat), ``every_other`` (deep dips on beats 1 and 3, half as
deep on 2 and 4) and ``double_time`` (dips on the beats and shallower ones on the "and"s).

Every track draws its own shape, speeds, lags, depths and accent style from its seed. The curves
are built on a fine grid over the whole track, sampled at each phrase's own frame times, and the
dependent channels are derived per phrase by :func:`~cc_motiongen.data.latents.assemble_latent`,
so velocity is exactly the contract's derivative of position inside every phrase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.data.latents import (
    assemble_latent,
    integrate_angular_velocity,
    phase_from_beats,
    quat_normalize,
)
from cc_motiongen.types import AudioFeatures

ACCENT_STYLES = ("every_beat", "every_other", "double_time")
WEAK_ACCENT = {"every_beat": 1.0, "every_other": 0.5, "double_time": 1.0}  # depth on beats 2, 4
HALF_BEAT_ACCENT = 0.6  # depth of double_time's dips on the "and"s, relative to the beat's
FINE_FPS = 240.0  # curves are built at this rate, then sampled at the phrase frames
ENVELOPE_SMOOTH_S = 0.25  # smoothing of RMS and centroid before they drive the motion
STABILITY_ACCEL = 5.0  # m/s^2 at which stability is 1/2
PATH_SAMPLES = 2048
TURN_SMOOTH_S = 0.3  # the body turns with the path's heading smoothed over this (Gaussian sigma)
MIN_FRAMES = 4  # the sanity checker's third difference needs four frames


@dataclass(frozen=True)
class Dancer:
    """Per-track style of the motion, drawn from the seed."""

    speed: float  # m/s at full energy
    rest: float  # fraction of speed kept at zero energy
    beat_dip: float  # fraction of speed lost on each beat
    bounce: float  # m of vertical dip on each beat
    radius: tuple[float, float]  # Lissajous half-extents (x, z), m
    lobes: int  # 1: an ellipse, 2: a figure of eight
    skew: float  # Lissajous phase (small: a large one folds the eight into a cusp)
    sway: float  # rad of the two-beat yaw sway
    tilt: float  # rad of the per-beat pitch/roll rock
    follow: float  # how much the body turns with the path
    energy_lag: float  # s
    tension_lag: float  # s
    tension: tuple[float, float]  # base and range
    momentum: float  # m^2/s^2 scale of the limbs' kinetic energy
    accent_width: float  # fraction of a beat (Gaussian sigma of a dip)
    accent_depth: float  # fraction of the limbs' kinetic energy lost at an accent
    landing: float  # fraction of speed left at a phrase end


def draw_dancer(seed: int) -> Dancer:
    rng = np.random.default_rng([seed, 3])
    u = rng.uniform
    return Dancer(
        speed=u(0.35, 1.0),
        rest=u(0.2, 0.45),
        beat_dip=u(0.25, 0.55),
        bounce=u(0.02, 0.06),
        radius=(u(0.8, 2.0), u(0.5, 1.5)),
        lobes=int(rng.integers(1, 3)),
        skew=u(-0.5, 0.5),
        sway=u(0.1, 0.4),
        tilt=u(0.03, 0.12),
        follow=u(0.2, 1.0),
        energy_lag=u(0.05, 0.25),
        tension_lag=u(0.05, 0.3),
        tension=(u(0.1, 0.3), u(0.4, 0.65)),
        momentum=u(0.5, 2.0),
        accent_width=u(0.1, 0.16),
        accent_depth=u(0.6, 0.9),
        landing=u(0.05, 0.2),
    )


def normalized_series(series: np.ndarray, fps: float, times: np.ndarray, lag: float) -> np.ndarray:
    """A feature series smoothed, scaled to [0, 1] by its 5th/95th percentiles, read at
    ``times - lag`` (the motion answers the music a little late)."""
    smooth = gaussian_filter1d(series.astype(np.float64), ENVELOPE_SMOOTH_S * fps, mode="nearest")
    low, high = np.percentile(smooth, [5, 95])
    scaled = np.clip((smooth - low) / max(high - low, 1e-9), 0.0, 1.0)
    return np.interp(times - lag, np.arange(series.size) / fps, scaled)


def landing_envelope(
    times: np.ndarray, edges: np.ndarray, period: float, floor: float
) -> np.ndarray:
    """1 away from phrase edges, ``floor`` exactly on them: a beat-long cosine on each side."""
    gap = np.min(np.abs(times[:, None] - edges[None, :]), axis=1)
    window = np.where(gap < period, 0.5 * (1.0 + np.cos(np.pi * gap / period)), 0.0)
    return 1.0 - (1.0 - floor) * window


def beat_count(times: np.ndarray, beats: np.ndarray) -> np.ndarray:
    """Unwrapped beats elapsed at ``times`` (phase plus whole beats), extrapolated at the ends."""
    k = np.clip(np.searchsorted(beats, times, side="right") - 1, 0, beats.size - 2)
    return k + (times - beats[k]) / (beats[k + 1] - beats[k])


def accent_times(
    beats: np.ndarray, pick: int, per_bar: int, style: str
) -> tuple[np.ndarray, np.ndarray]:
    """Accent times (seconds) and their relative depths in (0, 1] for a style.

    Every style has an accent on every beat; ``pick`` is the index of the first downbeat.
    """
    weak = ((np.arange(beats.size) - pick) % per_bar) % 2 == 1  # beats 2 and 4 of a 4/4 bar
    depth = np.where(weak, WEAK_ACCENT[style], 1.0)
    if style != "double_time":
        return beats, depth
    halves = beats[:-1] + 0.5 * np.diff(beats)
    times = np.concatenate([beats, halves])
    depths = np.concatenate([depth, np.full(halves.size, HALF_BEAT_ACCENT)])
    order = np.argsort(times, kind="stable")
    return times[order], depths[order]


def accent_dips(
    times: np.ndarray, accents: np.ndarray, depths: np.ndarray, width_s: float
) -> np.ndarray:
    """``(T,)`` in [0, 1]: the deeper Gaussian dip of the two accents either side of each time."""
    right = np.clip(np.searchsorted(accents, times), 0, accents.size - 1)
    left = np.clip(right - 1, 0, accents.size - 1)
    pair = np.stack([left, right])  # (2, T)
    profile = depths[pair] * np.exp(-0.5 * ((times - accents[pair]) / width_s) ** 2)
    return profile.max(axis=0)


def lissajous(d: Dancer, u: np.ndarray) -> np.ndarray:
    """``(T, 2)`` points (x, z) of the dancer's closed floor curve at parameters ``u``."""
    second = np.cos(u + d.skew) if d.lobes == 1 else np.sin(2 * u + d.skew)
    return np.stack([d.radius[0] * np.sin(u), d.radius[1] * second], axis=1)


def floor_path(d: Dancer, travelled: np.ndarray) -> np.ndarray:
    """``(T, 2)`` point on the closed Lissajous path after ``travelled`` metres."""
    u = np.linspace(0.0, 2 * np.pi, PATH_SAMPLES)
    curve = lissajous(d, u)
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    param = np.interp(np.mod(travelled, length[-1]), length, u)
    return lissajous(d, param)


def root_curves(
    d: Dancer, times: np.ndarray, beats: np.ndarray, energy: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Root position ``(T, 3)`` (relative to the first sample) and orientation ``(T, 4)``."""
    period = float(np.median(np.diff(beats)))
    count = beat_count(times, beats)
    dip = 0.5 * (1.0 + np.cos(2 * np.pi * count))  # 1 on every beat, 0 between
    landing = landing_envelope(times, edges, period, d.landing)
    speed = d.speed * (d.rest + (1.0 - d.rest) * energy) * landing * (1.0 - d.beat_dip * dip)
    dt = times[1] - times[0]
    floor = floor_path(d, np.concatenate([[0.0], np.cumsum(speed[:-1]) * dt]))
    height = -d.bounce * (0.5 + 0.5 * energy) * landing * dip
    position = np.stack([floor[:, 0], height, floor[:, 1]], axis=1)
    heading = np.unwrap(np.arctan2(*np.gradient(floor, dt, axis=0).T[::-1]))
    heading = gaussian_filter1d(heading, TURN_SMOOTH_S / dt, mode="nearest")  # no snap turns
    yaw = d.follow * heading + d.sway * np.sin(np.pi * count)
    pitch = d.tilt * np.sin(2 * np.pi * count) * landing
    roll = 0.5 * d.tilt * np.sin(np.pi * count + 0.7) * landing
    omega = np.stack([np.gradient(pitch, dt), np.gradient(yaw, dt), np.gradient(roll, dt)], 1)
    return position - position[0], integrate_angular_velocity(omega, dt)


def resample_at(times: np.ndarray, grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``(T,)`` or ``(T, C)`` samples on ``grid`` at ``times``."""
    if x.ndim == 1:
        return np.interp(times, grid, x)
    return np.stack([np.interp(times, grid, x[:, c]) for c in range(x.shape[1])], axis=1)


def synth_motion(
    seed: int,
    features: AudioFeatures,
    beats: np.ndarray,
    spans: list[tuple[float, float]],
    beats_per_bar: int,
    *,
    pick: int,
    fps: float,
    style: str,
) -> list[np.ndarray]:
    """One ``(F, 25)`` latent per span (start, end seconds), coupled to the track's music."""
    d = draw_dancer(seed)
    end = spans[-1][1]
    fine = np.arange(0.0, end + 2.0 / fps, 1.0 / FINE_FPS)
    edges = np.array([spans[0][0]] + [s[1] for s in spans])
    energy = normalized_series(features.rms, features.fps, fine, d.energy_lag)
    bright = normalized_series(features.spectral_centroid, features.fps, fine, d.tension_lag)
    position, quat = root_curves(d, fine, beats, energy, edges)
    period = float(np.median(np.diff(beats)))
    landing = landing_envelope(fine, edges, period, d.landing)
    accents, depths = accent_times(beats, pick, beats_per_bar, style)
    dips = accent_dips(fine, accents, depths, d.accent_width * period)
    limbs = d.momentum * (0.3 + 0.7 * energy) * landing * (1.0 - d.accent_depth * dips)
    root_speed = np.linalg.norm(np.gradient(position, fine, axis=0), axis=1)
    momentum = limbs + 0.5 * root_speed**2  # translation's share: it dips on the beats too
    tension = np.clip(d.tension[0] + d.tension[1] * bright, 0.0, 1.0)
    accel = np.linalg.norm(np.gradient(np.gradient(position, fine, axis=0), fine, axis=0), axis=1)
    stability = 1.0 / (1.0 + accel / STABILITY_ACCEL)
    out = []
    for start, stop in spans:
        t = start + np.arange(max(MIN_FRAMES, round((stop - start) * fps))) / fps
        out.append(
            assemble_latent(
                resample_at(t, fine, position),
                quat_normalize(resample_at(t, fine, quat)),
                resample_at(t, fine, tension),
                resample_at(t, fine, momentum),
                resample_at(t, fine, stability),
                phase_from_beats(t, beats),
                fps,
            )
        )
    return out
