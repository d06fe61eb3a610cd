"""The proximal refiner: a motion moved onto the sanity checks' bounds (docs/inference.md).

A few quasi-Newton gradient iterations (L-BFGS, ``refine_steps`` at most) on a torch copy of the
motion ``x`` (``(F, 25)``, physical units), followed by a projection, minimise the constraint
violations of the sanity checks plus a proximity term to the sample::

    L(x) = sum_k violation_k(x) + refine_proximity * mean(((x - P(x0)) / s) ** 2)

``x0`` is the sample, ``s`` the per-channel scale (the data's std when given, else the
sample's own) and ``P`` the projection onto the latent contract (types.py): quaternions
normalised and sign-aligned to their predecessor, phase unwrapped, held where it would move
backward and wrapped into [0, 1), velocity and acceleration the time derivatives of position and
velocity. For the sample itself, position, velocity and acceleration are replaced by the nearest
coherent triple (:class:`~cc_motiongen.model.contract.CoherentProjection`, weighted least
squares in the scale ``s``; the solver the in-loop projection shares), so
neither the stated position nor the stated derivatives are trusted blindly; after the
iterations ``x`` is projected again, its derivatives following the moved position.

The violations (quaternion norm, sign and step; velocity and acceleration coherence; backward
phase; jerk above half the checker's percentile threshold) are zero at a projected point except
jerk and rotation steps, which the gradient reduces. The phase rate against the tempo is not
refined. Whether the refined motion is kept is the assessor's decision (``inference/select.py``: it
is re-checked and re-scored and kept only if it passes and its musicality does not fall by more
than ``refine.score_margin``).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize
import torch

from cc_motiongen.config import RefineConfig, SanityConfig
from cc_motiongen.errors import ShapeError
from cc_motiongen.inference.smoothing import least_smoothing
from cc_motiongen.model.contract import (
    CoherentProjection,
    channel_scale,
    monotone_phase,
    one_thread,
    phase_steps,
    unit_quaternions,
)
from cc_motiongen.types import MotionDim, time_derivative

JERK_TARGET = 0.5  # aim the jerk hinge at this fraction of the sanity percentile threshold
ANGLE_TARGET = 0.5  # aim the rotation-step hinge at this fraction of the sanity maximum
GRADIENT_TERMS = ("jerk", "quat_step")  # the violations projection cannot remove
LBFGS_HISTORY = 20
LBFGS_TOLERANCE = 1e-9
LBFGS_EVALUATIONS = 2  # objective evaluations per iteration at most (line search included)


def _jerk(position: torch.Tensor, fps: float) -> torch.Tensor:
    """|third difference of position| per frame, dt = 1/fps, ``(F - 3,)`` (as the checker)."""
    jerk = torch.diff(position, n=3, dim=0) * fps**3
    return torch.sqrt(torch.sum(jerk**2, dim=1) + 1e-12)  # smooth at 0: no NaN gradient


def _relative(err: torch.Tensor, ref: torch.Tensor, floor: float) -> torch.Tensor:
    """Mean squared error of ``err`` relative to the RMS magnitude of ``ref`` (floored)."""
    scale = torch.sqrt(torch.mean(ref**2)).clamp_min(floor)
    return torch.mean(err**2) / scale**2


class ProximalRefiner:
    """Projected-gradient refinement of one ``(F, 25)`` motion (see the module docstring)."""

    def __init__(self, refine: RefineConfig, sanity: SanityConfig) -> None:
        self.steps = refine.steps
        self.proximity = refine.proximity
        self.smooth = refine.smooth
        self.sanity = sanity

    def violations(self, x: torch.Tensor, fps: float) -> dict[str, torch.Tensor]:
        """Each constraint's violation as a scalar tensor (zero when satisfied)."""
        cfg = self.sanity
        pos, vel, acc = (
            x[:, MotionDim.POSITION],
            x[:, MotionDim.VELOCITY],
            x[:, MotionDim.ACCELERATION],
        )
        quat = x[:, MotionDim.QUATERNION]
        norm = torch.linalg.vector_norm(quat, dim=1)
        dots = torch.sum(quat[1:] * quat[:-1], dim=1) / (norm[1:] * norm[:-1]).clamp_min(1e-8)
        cos_target = float(np.cos(np.deg2rad(cfg.quat_max_angle_deg * ANGLE_TARGET) / 2.0))
        jerk_target = cfg.jerk_percentile * JERK_TARGET
        # Coherence is restored by the projection; these terms measure it (detached: a gradient
        # through the difference would make position jagged, the adjoint being high-frequency).
        dv = time_derivative(pos, fps).detach()
        da = time_derivative(vel, fps).detach()
        return {
            "quat_norm": torch.mean((norm - 1.0) ** 2),
            "quat_sign": torch.mean(torch.relu(-dots) ** 2),
            "quat_step": torch.mean(torch.relu(cos_target - dots.abs()) ** 2),
            "velocity": _relative(vel - dv, dv, cfg.coherence_floor),
            "acceleration": _relative(acc - da, da, cfg.coherence_floor),
            "phase_backward": torch.mean(
                torch.relu(-self._phase_steps(x[:, MotionDim.PHASE])) ** 2
            ),
            "jerk": torch.mean(torch.relu(_jerk(pos, fps) - jerk_target) ** 2) / jerk_target**2,
        }

    def _phase_steps(self, phase: torch.Tensor) -> torch.Tensor:
        """Frame-to-frame phase change, a drop of at least ``phase_wrap_min`` read as a wrap
        (the checker's rule)."""
        return phase_steps(phase, self.sanity.phase_wrap_min)

    def project(
        self, x: torch.Tensor, fps: float, coherence: CoherentProjection | None = None
    ) -> torch.Tensor:
        """Project onto the latent contract: unit sign-continuous quaternions, coherent
        derivatives, monotone phase in [0, 1). Idempotent.

        Derivatives come from ``coherence`` (the nearest coherent triple) when given, else
        they are rebuilt from position (what the steps after the anchor use: the anchor is
        coherent and the gradient moves position, so its derivatives follow it).
        """
        x = x.detach().clone()
        # Unit and sign-aligned: q and -q are one rotation (the shared contract, time last).
        x[:, MotionDim.QUATERNION] = unit_quaternions(x[:, MotionDim.QUATERNION].T).T
        if coherence is None:  # derivatives rebuilt from position
            x[:, MotionDim.VELOCITY] = time_derivative(x[:, MotionDim.POSITION], fps)
            x[:, MotionDim.ACCELERATION] = time_derivative(x[:, MotionDim.VELOCITY], fps)
        else:  # the nearest coherent (position, velocity, acceleration)
            groups = (MotionDim.POSITION, MotionDim.VELOCITY, MotionDim.ACCELERATION)
            values = coherence(*(x[:, g].numpy() for g in groups))
            for group, value in zip(groups, values, strict=True):
                x[:, group] = torch.as_tensor(value, dtype=x.dtype)
        x[:, MotionDim.PHASE] = monotone_phase(x[:, MotionDim.PHASE], self.sanity.phase_wrap_min)
        return x

    def refine(
        self,
        motion: np.ndarray,
        fps: float,
        scale: np.ndarray | None = None,
        tempo: float | None = None,
    ) -> np.ndarray:
        """Refined copy of ``motion`` ``(F, 25)``, float32; ``motion`` itself is untouched.

        ``scale`` ``(25,)`` is the metric of the projection and the proximity term (pass the
        data's std, i.e. the normaliser's ``motion_std``); None uses the sample's own std.
        The anchor is the projected sample ``P(x0)``: what projection repairs exactly (norms,
        signs, derivatives, phase order) needs no gradient, and when the constraints it cannot
        enforce (jerk, rotation steps) are already met, the projection is the answer.
        """
        if motion.ndim != 2 or motion.shape[1] != MotionDim.CHANNELS or motion.shape[0] < 4:
            raise ShapeError("refinement needs motion (F >= 4, 25)", found=motion.shape)
        if self.smooth:  # stage 1: the least low-pass filtering meeting jerk and rotation bounds
            motion, _ = least_smoothing(motion, fps, self.sanity, tempo)
        scales = channel_scale(motion, scale)
        coherence = CoherentProjection(motion.shape[0], fps, scales)
        anchor = self.project(torch.as_tensor(np.asarray(motion, np.float64)), fps, coherence)
        with torch.no_grad():
            active = float(sum(self.violations(anchor, fps)[k] for k in GRADIENT_TERMS))
        if active == 0.0:  # nothing left that needs a gradient: the projection is the answer
            return anchor.numpy().astype(np.float32)
        moved = self._descend(anchor, torch.as_tensor(scales), fps)
        with torch.no_grad():  # the projection: derivatives follow the moved position
            refined = self.project(moved, fps)
        return refined.numpy().astype(np.float32)

    def _descend(self, anchor: torch.Tensor, s: torch.Tensor, fps: float) -> torch.Tensor:
        """``anchor + s * delta`` after L-BFGS on the violations plus the proximity term.

        SciPy's L-BFGS-B (no bounds) with the gradient from torch autograd, in float64: the
        active terms are smooth hinges on position and rotation steps, where quasi-Newton steps
        remove high-frequency jerk in a few iterations (Adam needed 100-200 steps for the same;
        docs/inference.md). Not ``torch.optim.LBFGS``: constructing any torch optimizer imports
        ``torch._dynamo``, ~1.4 s that a song's first refinement paid (SciPy is loaded already).
        """
        shape = anchor.shape

        def objective(flat: np.ndarray) -> tuple[float, np.ndarray]:
            delta = torch.from_numpy(flat.reshape(shape)).requires_grad_(True)
            loss = sum(self.violations(anchor + s * delta, fps).values())
            loss = loss + self.proximity * torch.mean(delta**2)
            loss.backward()
            assert delta.grad is not None  # delta is a leaf that requires a gradient
            return float(loss.detach()), delta.grad.numpy().ravel()

        with one_thread():
            found = scipy.optimize.minimize(
                objective,
                np.zeros(anchor.numel()),
                jac=True,
                method="L-BFGS-B",
                options={
                    "maxiter": self.steps,
                    "maxfun": LBFGS_EVALUATIONS * self.steps,
                    "maxcor": LBFGS_HISTORY,
                    "gtol": LBFGS_TOLERANCE,
                    "ftol": LBFGS_TOLERANCE**2,
                },
            )
        return anchor + s * torch.from_numpy(found.x.reshape(shape))

    def violation_values(self, motion: np.ndarray, fps: float) -> dict[str, float]:
        """The violations of a numpy motion as plain floats (for reports)."""
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(motion, dtype=np.float64))
            return {k: float(v) for k, v in self.violations(x, fps).items()}
