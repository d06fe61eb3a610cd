"""Hard plausibility checks of motion latents, vectorised over candidates (docs/selection.md).

:class:`SanityChecker` measures every sub-check of every candidate of an ``(N, F, 25)`` batch at
once in NumPy (float64), then writes one :class:`~cc_motiongen.types.SanityReport` per
candidate. Each sub-check is "measured value <= threshold"; the report keeps both, so a failure
says by how much it failed. ``check(traj)`` is literally ``check_batch(traj.data[None], ...)[0]``,
so the single and batched paths can never disagree.

Sub-checks, in report order (``CHECK_NAMES``):

* ``finite``: the count of non-finite values must be 0. If it fails, every other check of that
  candidate is reported skipped (``passed=None``): derivatives of NaN mean nothing.
* ``max_abs``: the largest |value| of any channel; the sampler's x0 clamp uses the same bound
  (``model.clamp.x0_clamp``).
* ``jerk_max`` / ``jerk_percentile``: the third time derivative of position, the third finite
  difference with dt = 1/fps (``np.diff(p, 3) * fps**3``), its magnitude per frame; both the
  maximum and the ``jerk_quantile`` percentile must pass.
* ``quaternion_norm``: max |‖q‖ - 1|.
* ``quaternion_continuity``: the largest frame-to-frame rotation angle in degrees,
  ``2 * arccos(|<q_t, q_t+1>|)`` of the normalised quaternions (per frame, in the frame rate
  the motion is given at). Taking |dot| is the same as first
  flipping signs so consecutive dot products are non-negative: a sign flip alone costs 0 degrees.
* ``phase_range``: how far phase leaves [0, 1] (0 when inside); threshold ``phase_tol``.
* ``phase_monotonic``: the largest backward step that is not a wrap-around (a drop of at least
  ``phase_wrap_min`` is a wrap).
* ``phase_rate``: only when tempo is known: the relative error of the least-squares slope of the
  unwrapped phase (cycles per second) against ``tempo / 60``.
* ``velocity_coherence``: ``max_t ‖v_t - D[p]_t‖ / (rms_t ‖D[p]_t‖ + floor)``, with ``D`` the
  latent contract's central difference: the worst frame's error relative to the clip's typical
  speed (a per-frame denominator would blow up wherever the motion rests).
* ``acceleration_coherence``: the same for acceleration against ``D[v]`` (optional).
* ``tension_range``: how far tension leaves [0, 1] (an extension ratio; 0 when inside).
* ``momentum_range``: how far momentum (a kinetic energy, m^2/s^2) falls below 0.
* ``stability_range``: how far stability leaves [0, 1] (ground truth lies in (0, 1]).
* ``curvature_range``: the largest curvature magnitude ``max_t ‖curvature_t‖`` (1/m).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import (
    RANGES,
    jerk_magnitude,
    phase_rate,
    phase_wraps,
    range_excess,
    time_derivative,
)
from cc_motiongen.errors import DataError
from cc_motiongen.types import CheckResult, MotionDim, MotionTrajectory, SanityReport
from cc_motiongen.validation.beats import check_fps, check_motion_batch

CHECK_NAMES: tuple[str, ...] = (
    "finite",
    "max_abs",
    "jerk_max",
    "jerk_percentile",
    "quaternion_norm",
    "quaternion_continuity",
    "phase_range",
    "phase_monotonic",
    "phase_rate",
    "velocity_coherence",
    "acceleration_coherence",
    "tension_range",
    "momentum_range",
    "stability_range",
    "curvature_range",
)
MIN_FRAMES = 4  # a third difference needs four frames
SECONDS_PER_MINUTE = 60.0
COMPUTE_DTYPE = np.float32
NORM_EPS = 1e-12  # quaternions shorter than this are treated as zero (continuity angle 180)
BOUNDED = (MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY)  # the *_range order


# ---------------------------------------------------------------- measurements, (N, F, 25) -> (N,)


def quaternion_norms(motion: np.ndarray) -> np.ndarray:
    """``(N, F)`` length of the quaternion channels."""
    q = motion[..., MotionDim.QUATERNION]
    return np.sqrt(np.sum(q * q, axis=-1))


def max_rotation_deg(motion: np.ndarray, norms: np.ndarray) -> np.ndarray:
    """``(N,)`` largest frame-to-frame rotation angle, sign-flip invariant, in degrees.

    The angle ``2 arccos(|<q_t, q_t+1>|)`` of unit quaternions falls as |dot| grows, so the
    largest angle is the one of the smallest |dot| (arccos runs on N numbers, not N x F).
    """
    q = motion[..., MotionDim.QUATERNION] / np.maximum(norms, NORM_EPS)[..., None]
    dots = np.abs(np.sum(q[:, 1:] * q[:, :-1], axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(dots.min(axis=1), 0.0, 1.0)))


def coherence_error(stated: np.ndarray, source: np.ndarray, fps: float, floor: float) -> np.ndarray:
    """``(N,)`` worst-frame ‖stated - D[source]‖ relative to the clip's rms ‖D[source]‖ + floor."""
    reference = time_derivative(source, fps)
    error = stated - reference
    worst = np.sqrt(np.sum(error * error, axis=-1).max(axis=1))  # sqrt after the max
    scale = np.sqrt(np.mean(np.sum(reference * reference, axis=-1), axis=1)) + floor
    return worst / scale


Values = tuple[np.ndarray, ...]  # one (N,) array per check of a group


def _max_abs(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    return (np.maximum(m.max(axis=(1, 2)), -m.min(axis=(1, 2))),)  # no |m| temporary


def _jerk(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    jerk = jerk_magnitude(m[..., MotionDim.POSITION], fps)
    return jerk.max(axis=1), np.percentile(jerk, c.jerk_quantile, axis=1)


def _quaternion(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    norms = quaternion_norms(m)
    return np.abs(norms - 1.0).max(axis=1), max_rotation_deg(m, norms)


def _phase(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    phase = m[..., MotionDim.PHASE]
    outside = np.maximum(np.maximum(-phase.min(axis=1), phase.max(axis=1) - 1.0), 0.0)
    steps = np.diff(phase, axis=1)
    backward = np.where(phase_wraps(steps, c.phase_wrap_min), 0.0, -steps)  # not backward
    monotonic = np.maximum(backward.max(axis=1), 0.0)
    if tempo is None:
        return outside, monotonic, np.full(m.shape[0], np.nan)
    expected = tempo / SECONDS_PER_MINUTE  # one phase cycle per beat
    rate = phase_rate(phase, fps, c.phase_wrap_min)
    return outside, monotonic, np.abs(rate / expected - 1.0)


def _velocity(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    vel, pos = m[..., MotionDim.VELOCITY], m[..., MotionDim.POSITION]
    return (coherence_error(vel, pos, fps, c.coherence_floor),)


def _acceleration(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    if not c.check_acceleration:
        return (np.full(m.shape[0], np.nan),)
    acc, vel = m[..., MotionDim.ACCELERATION], m[..., MotionDim.VELOCITY]
    return (coherence_error(acc, vel, fps, c.coherence_floor),)


def _ranges(m: np.ndarray, fps: float, tempo: float | None, c: SanityConfig) -> Values:
    curvature = m[..., MotionDim.CURVATURE]
    bounded = tuple(range_excess(m[..., ch], *RANGES[ch]) for ch in BOUNDED)
    return (*bounded, np.sqrt(np.sum(curvature * curvature, axis=-1).max(axis=1)))


Measure = Callable[[np.ndarray, float, float | None, SanityConfig], Values]
# Checks that share an intermediate (jerk, normalised quaternions, phase steps) are measured
# together; the names follow CHECK_NAMES order.
MEASURES: tuple[tuple[tuple[str, ...], Measure], ...] = (
    (("max_abs",), _max_abs),
    (("jerk_max", "jerk_percentile"), _jerk),
    (("quaternion_norm", "quaternion_continuity"), _quaternion),
    (("phase_range", "phase_monotonic", "phase_rate"), _phase),
    (("velocity_coherence",), _velocity),
    (("acceleration_coherence",), _acceleration),
    (("tension_range", "momentum_range", "stability_range", "curvature_range"), _ranges),
)


# ---------------------------------------------------------------- the checker


class SanityChecker:
    """Deterministic plausibility checks of motion latents with thresholds from ``SanityConfig``."""

    def __init__(self, config: SanityConfig) -> None:
        self.config = config

    def thresholds(self) -> dict[str, float]:
        """The threshold of every check, by name (``finite`` allows 0 non-finite values)."""
        c = self.config
        return {
            "finite": 0.0,
            "max_abs": float(c.max_abs),
            "jerk_max": c.jerk_max,
            "jerk_percentile": c.jerk_percentile,
            "quaternion_norm": c.quat_norm_tol,
            "quaternion_continuity": c.quat_max_angle_deg,
            "phase_range": c.phase_tol,
            "phase_monotonic": c.phase_backward_tol,
            "phase_rate": c.phase_rate_tol,
            "velocity_coherence": c.velocity_rel_tol,
            "acceleration_coherence": c.acceleration_rel_tol,
            "tension_range": c.tension_tol,
            "momentum_range": c.momentum_tol,
            "stability_range": c.stability_tol,
            "curvature_range": c.curvature_max,
        }

    def check(self, traj: MotionTrajectory, tempo: float | None = None) -> SanityReport:
        """Check one trajectory: exactly ``check_batch(traj.data[None], traj.fps, tempo)[0]``."""
        return self.check_batch(traj.data[None], traj.fps, tempo)[0]

    def check_batch(
        self, motion: np.ndarray, fps: float, tempo: float | None = None
    ) -> list[SanityReport]:
        """Check ``(N, F, 25)`` candidates at once; one report per candidate, in order."""
        batch = check_motion_batch(motion, MIN_FRAMES, dtype=None)
        fps = check_fps(fps)
        tempo = _check_tempo(tempo)
        values = self.measure(batch, fps, tempo)
        return self._reports(values, tempo is not None)

    def measure(self, motion: np.ndarray, fps: float, tempo: float | None) -> dict[str, np.ndarray]:
        """``(N,)`` measured value of every check; non-finite candidates are measured as zeros."""
        finite_count = np.sum(~np.isfinite(motion), axis=(1, 2)).astype(np.float64)
        finite = finite_count == 0
        values = {"finite": finite_count}
        with np.errstate(over="ignore", invalid="ignore"):  # huge finite input: inf fails
            # float32 is ample for thresholds of a few digits and halves the memory traffic.
            clean = motion.astype(COMPUTE_DTYPE, copy=False)
            if not finite.all():
                clean = np.where(finite[:, None, None], clean, COMPUTE_DTYPE(0.0))
            for names, measure in MEASURES:
                values.update(zip(names, measure(clean, fps, tempo, self.config), strict=True))
        # Overflow (values near the float limit) can leave NaN: off the scale, so it fails.
        return {
            name: np.where(np.isnan(v), np.inf, v).astype(np.float64) for name, v in values.items()
        }

    def _reports(self, values: dict[str, np.ndarray], has_tempo: bool) -> list[SanityReport]:
        thresholds = self.thresholds()
        skipped = {"phase_rate": not has_tempo}
        skipped["acceleration_coherence"] = not self.config.check_acceleration
        finite = (values["finite"] == 0).tolist()
        # Plain Python lists first: building records from NumPy scalars is the slow part.
        columns = [
            (name, values[name].tolist(), (values[name] <= thresholds[name]).tolist())
            for name in CHECK_NAMES
        ]
        reports = []
        for n, ok in enumerate(finite):  # building records only; all numbers are computed
            checks = tuple(
                CheckResult(name, passed[n], value[n], thresholds[name])
                if name == "finite" or (ok and not skipped.get(name, False))
                else CheckResult(name, None, None, thresholds[name])
                for name, value, passed in columns
            )
            reports.append(SanityReport(all(c.passed is not False for c in checks), checks))
        return reports


def _check_tempo(tempo: float | None) -> float | None:
    if tempo is None:
        return None
    if not np.isfinite(tempo) or tempo <= 0:
        raise DataError("tempo must be a finite positive bpm", key="tempo", found=tempo)
    return float(tempo)
