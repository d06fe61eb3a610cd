"""The proximal refiner: a motion moved onto the sanity checks' bounds (docs/inference.md).

A few quasi-Newton gradient iterations (L-BFGS, ``refine_steps`` at most) on a torch copy of the
motion ``x`` (``(F, 25)``, physical units), followed by a projection, minimise the constraint
violations of the sanity checks plus a proximity term to the sample::

    L(x) = sum_k violation_k(x) + refine_proximity * mean(((x - P(x0)) / s) ** 2)

``x0`` is the sample, ``s`` the per-channel scale (the data's std when given, else the
sample's own) and ``P`` the projection onto the latent contract, the one the sampler applies
(:class:`~cc_motiongen.model.projection.ContractProjection`, in the metric ``s``): quaternions
unit and sign-continuous, angular velocity and curvature derived, tension, momentum and
stability in their ranges, phase monotone, at the tempo's rate when it is known, in [0, 1).
For the sample itself, position, velocity and acceleration are replaced by the nearest coherent
triple (weighted least squares in the scale ``s``), so neither the stated position nor the
stated derivatives are trusted blindly (the quaternion likewise against its angular velocity);
after the iterations ``x`` is projected again with its position and quaternion kept, their
derivatives following the moved path.

The violations (quaternion norm, sign and step; velocity and acceleration coherence; backward
phase; jerk above half the checker's percentile threshold) are zero at a projected point except
jerk and rotation steps, which the gradient reduces. Whether the refined motion is kept is the
assessor's decision (``inference/select.py``: it is re-checked and re-scored and kept only if it
passes and its musicality does not fall by more than ``refine.score_margin``).
"""

from __future__ import annotations

import numpy as np
import torch

from cc_motiongen.config import RefineConfig, SanityConfig
from cc_motiongen.contract import jerk_magnitude, phase_steps, time_derivative
from cc_motiongen.errors import ShapeError
from cc_motiongen.inference.smoothing import least_smoothing
from cc_motiongen.model.projection import ContractProjection, channel_scale, one_thread
from cc_motiongen.types import MotionDim

JERK_TARGET = 0.5  # aim the jerk hinge at this fraction of the sanity percentile threshold
ANGLE_TARGET = 0.5  # aim the rotation-step hinge at this fraction of the sanity maximum
GRADIENT_TERMS = ("jerk", "quat_step")  # the violations projection cannot remove
LBFGS_HISTORY = 20
LBFGS_TOLERANCE = 1e-9
LBFGS_EVALUATIONS = 2  # objective evaluations per iteration at most (line search included)
JERK_EPS = 1e-12  # inside the jerk's square root: smooth at 0, no NaN gradient
PROJECTIONS_KEPT = 4  # metrics whose projection (and its linear maps) a refiner keeps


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
        self._projections: dict[bytes, ContractProjection] = {}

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
        jerk = jerk_magnitude(pos, fps, eps=JERK_EPS)
        phase = x[:, MotionDim.PHASE]
        return {
            "quat_norm": torch.mean((norm - 1.0) ** 2),
            "quat_sign": torch.mean(torch.relu(-dots) ** 2),
            "quat_step": torch.mean(torch.relu(cos_target - dots.abs()) ** 2),
            "velocity": _relative(vel - dv, dv, cfg.coherence_floor),
            "acceleration": _relative(acc - da, da, cfg.coherence_floor),
            "phase_backward": torch.mean(torch.relu(-phase_steps(phase, cfg.phase_wrap_min)) ** 2),
            "jerk": torch.mean(torch.relu(jerk - jerk_target) ** 2) / jerk_target**2,
        }

    def projection(self, scale: np.ndarray) -> ContractProjection:
        """The contract's projection in the metric ``scale`` ``(25,)`` (one kept per metric:
        its linear maps are built once per frame count)."""
        key = np.asarray(scale, np.float64).tobytes()
        if key not in self._projections:
            if len(self._projections) >= PROJECTIONS_KEPT:
                self._projections.clear()
            self._projections[key] = ContractProjection(self.sanity, None, scale)
        return self._projections[key]

    def project(
        self,
        x: torch.Tensor,
        fps: float,
        scale: np.ndarray | None = None,
        tempo: float | None = None,
        keep_path: bool = False,
    ) -> torch.Tensor:
        """``(F, 25)`` motion projected onto the latent contract (the sampler's projection,
        :meth:`ContractProjection.physical`, in the metric ``scale``; None: the motion's own
        std). Idempotent up to float rounding. ``keep_path``: derivatives rebuilt from the
        stated position and quaternion (what the steps after the anchor use: the gradient moved
        them, so their derivatives follow) instead of the nearest coherent paths."""
        x = x.detach()
        scales = channel_scale(x.numpy() if scale is None else None, scale)
        with torch.no_grad():
            out = self.projection(scales).physical(x.T[None], fps, tempo, keep_path=keep_path)
        return out[0].T.contiguous()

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
        anchor = self.project(torch.as_tensor(np.asarray(motion, np.float64)), fps, scales, tempo)
        with torch.no_grad():
            active = float(sum(self.violations(anchor, fps)[k] for k in GRADIENT_TERMS))
        if active == 0.0:  # nothing left that needs a gradient: the projection is the answer
            return anchor.numpy().astype(np.float32)
        moved = self._descend(anchor, torch.as_tensor(scales), fps)
        refined = self.project(moved, fps, scales, tempo, keep_path=True)
        return refined.numpy().astype(np.float32)

    def _descend(self, anchor: torch.Tensor, s: torch.Tensor, fps: float) -> torch.Tensor:
        """``anchor + s * delta`` after L-BFGS on the violations plus the proximity term.

        SciPy's L-BFGS-B (no bounds) with the gradient from torch autograd, in float64: the
        active terms are smooth hinges on position and rotation steps, where quasi-Newton steps
        remove high-frequency jerk in a few iterations (Adam needed 100-200 steps for the same;
        docs/inference.md). Not ``torch.optim.LBFGS``: constructing any torch optimizer imports
        ``torch._dynamo``, ~1.4 s that a song's first refinement paid (SciPy is loaded already).
        """
        import scipy.optimize  # 0.3 s of imports, paid only by a phrase that is refined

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
