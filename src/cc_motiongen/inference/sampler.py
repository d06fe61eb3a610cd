"""Speculative sampling: N candidates -> sanity checks -> ranking -> result (docs/inference.md).

:meth:`SpeculativeSampler.generate` is one phrase of generation:

1. the condition's audio features are resampled to the requested motion frames, normalised with
   the model's statistics and expanded over the candidates of a round;
2. candidate ``k`` is drawn by DDIM with its own generator, ``seed = sampling.seed + k``, in
   rounds of at most ``sampling.max_batch``, de-normalised to physical units and sanity-checked
   (the round loop, ``inference/draw.py``);
3. the passing ones are scored for musicality and every one gets the Beat Alignment Score both
   ways; candidates are ranked passed-before-failed, then by score (failed ones from least to
   most bad), and the best is optionally refined (the assessor, ``inference/select.py``).

Adaptive mode (``min_passing`` K, ``max_candidates`` M) keeps drawing rounds until K candidates
pass or M are drawn; seeds keep counting. When none passes, the result's ``verdict`` says so
and the least-bad candidate is still returned, marked failed; the metrics stay numbers (scores
0.0). Whole songs (inference/song.py) call ``generate`` once per phrase, passing the previous
phrase's tail as ``inpaint``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from cc_motiongen.checkpoint.exported import LoadedModel
from cc_motiongen.config import (
    MusicalityConfig,
    RefineConfig,
    SamplingConfig,
    SanityConfig,
    Settings,
    UNetConfig,
)
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.device import resolve_precision
from cc_motiongen.errors import ShapeError
from cc_motiongen.inference.draw import DrawJob, Inpaint, Rounds, draw_jobs
from cc_motiongen.inference.plan import plan
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.inference.select import Assessor, RefinementOutcome, rank_candidates, verdict
from cc_motiongen.model.clamp import Clip, x0_clamp
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.model.guidance import sampling_scales
from cc_motiongen.model.projection import Beats, ContractProjection, chain
from cc_motiongen.results import GenerationMetrics, GenerationResult
from cc_motiongen.types import AudioCondition, Candidate, MotionDim, SanityReport, resample_time
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

MIN_FRAMES = 16  # the shortest phrase: the checks and the scorer need a few frames
TIMER_KEYS = ("diffusion", "validation", "refinement")  # where a generation's seconds go


class SpeculativeSampler:
    """Draws, checks, scores, ranks and optionally refines candidates for one condition."""

    def __init__(
        self,
        denoiser: torch.nn.Module,
        diffusion: GaussianDiffusion,
        normalizer: Normalizer,
        *,
        fps: float,
        unet: UNetConfig,
        sampling: SamplingConfig,
        sanity: SanityConfig,
        musicality: MusicalityConfig,
        refine: RefineConfig | None = None,
        clip: Clip | None = None,
        grid_frames: int | None = None,
        phrase_beats: int | None = None,
        phrase_frame: str = "world",
    ) -> None:
        self.denoiser = denoiser.eval()
        self.phrase_frame = phrase_frame  # the frame the model was trained in (data.phrase_frame)
        # The model was trained on phrases resampled to ``grid_frames`` frames (data.target_frames):
        # drawing on that grid and resampling to the requested frames keeps the motion's time
        # scale (velocity vs position per frame) the one the model learned.
        self.grid_frames = grid_frames if sampling.frame_grid == "model" else None
        self.phrase_beats = phrase_beats  # beats of a full training phrase (bars x beats per bar)
        self.grid_multiple = 2 ** (len(unet.channel_mults) - 1)
        self.diffusion = diffusion
        self.normalizer = normalizer
        self.fps = float(fps)
        self.sampling = sampling
        self.refine = refine or RefineConfig()
        self.assessor = Assessor(
            SanityChecker(sanity),
            MusicalityScorer(musicality),
            ProximalRefiner(self.refine, sanity),
            fps=self.fps,
            config=self.refine,
            bas_sigma=musicality.bas_sigma_s,
            scale=normalizer.motion_std,
        )
        self.clip = clip
        self.projection = ContractProjection(sanity, normalizer.motion_mean, normalizer.motion_std)
        # Resolved once, so a precision this device cannot compute natively fails before sampling.
        device_type = next(denoiser.parameters()).device.type
        self.precision = resolve_precision(sampling.precision, device_type, "sampling.precision")
        self.audio_channels = unet.audio_channels  # the width the model was trained on
        self.context_dim = unet.context_dim

    @classmethod
    def from_model(
        cls, loaded: LoadedModel, settings: Settings | None = None
    ) -> SpeculativeSampler:
        """A sampler for a :class:`~cc_motiongen.checkpoint.LoadedModel`. Motion fps and the
        diffusion come from the model (its ``timestep_spacing`` too unless ``settings`` set it);
        sampling, sanity, musicality and the x0 clamp (``diffusion.clip_x0``, ``clip_value``,
        checked against that sanity section) from ``settings``, else the model's settings."""
        user = settings or loaded.settings
        clip = x0_clamp(user.diffusion, user.sanity, loaded.normalizer)
        return cls(
            loaded.denoiser,
            loaded.diffusion.with_spacing(user.diffusion),
            loaded.normalizer,
            fps=loaded.settings.motion.fps,
            unet=loaded.settings.unet,
            sampling=user.sampling,
            sanity=user.sanity,
            musicality=user.musicality,
            refine=user.refine,
            clip=clip,
            grid_frames=loaded.settings.data.target_frames,
            phrase_beats=loaded.settings.audio.bars_per_phrase
            * loaded.settings.audio.beats_per_bar,
            phrase_frame=loaded.settings.data.phrase_frame,
        )

    def draw_frames(self, frames: int, tempo: float | None = None) -> int:
        """Grid frames to draw (and inpaint) an output of ``frames`` at ``tempo`` on: the model's
        phrase grid for a full phrase, a proportionally shorter one for a lead-in or tail (on
        the full grid its motion is squeezed, 2-4x too fast), ``frames`` itself when native."""
        if self.grid_frames is None:
            return frames
        if tempo is None or not tempo > 0 or self.phrase_beats is None:
            return self.grid_frames
        full = self.phrase_beats * 60.0 / tempo * self.fps  # a full phrase's output frames
        m = self.grid_multiple
        short = m * math.ceil(self.grid_frames * frames / full / m)
        return int(min(self.grid_frames, max(short, MIN_FRAMES)))

    # ---------------------------------------------------------------- one phrase

    def generate(
        self,
        condition: AudioCondition,
        frames: int,
        sampling: SamplingConfig | None = None,
        inpaint: Inpaint | None = None,
    ) -> GenerationResult:
        """Generate one phrase of ``frames`` motion frames for ``condition``.

        ``sampling`` overrides the sampler's config for this call; ``inpaint`` = (known motion
        ``(1, 25, G)`` normalised, mask ``(1, 1, G)``) fixes frames for continuity, on the draw
        grid ``G = self.draw_frames(frames, condition.tempo)``.
        """
        if frames < MIN_FRAMES:
            raise ShapeError(
                "too few motion frames to generate", expected=f">= {MIN_FRAMES}", found=frames
            )
        cfg = sampling or self.sampling
        start = time.perf_counter()
        job = DrawJob(condition, frames, cfg.seed, inpaint)
        drawn = draw_jobs(self, [job], cfg, Rounds.of(plan(cfg)), cfg.max_batch)[0]
        return self.select(
            drawn.motions,
            drawn.seeds,
            drawn.reports,
            condition,
            cfg,
            timer=drawn.timer(),
            start=start,
        )

    def select(
        self,
        motions: np.ndarray,
        seeds: list[int],
        reports: list[SanityReport],
        condition: AudioCondition,
        cfg: SamplingConfig | None = None,
        *,
        order: Callable[[list[Candidate]], list[Candidate]] = rank_candidates,
        timer: dict[str, float] | None = None,
        start: float | None = None,
    ) -> GenerationResult:
        """Steps 3-4 of :meth:`generate` on drawn candidates: score, rank (``order``), refine.

        ``motions (n, F, 25)`` physical with their ``seeds`` and sanity ``reports``; ``timer``
        and ``start`` carry the drawing's time into the metrics (``cc-motiongen evaluate`` draws
        once and selects many ways).
        """
        cfg = cfg or self.sampling
        start = time.perf_counter() if start is None else start
        timer = timer or dict.fromkeys(TIMER_KEYS, 0.0)
        tick = time.perf_counter()
        candidates = self.assessor.candidates(motions, seeds, condition, reports)
        timer["validation"] += time.perf_counter() - tick
        ranked = order(candidates)
        best, outcome = ranked[0], None
        if self.refine.enabled:
            best, outcome = self.assessor.refine_ranked(ranked, condition, timer)
        metrics = self._metrics(candidates, best, outcome, timer, time.perf_counter() - start)
        shown = tuple(ranked) if cfg.return_all else (ranked[0],)
        return GenerationResult(
            best=best,
            candidates=shown,
            metrics=metrics,
            fps=self.fps,
            verdict=verdict(candidates, best, outcome),
            refinement=None if outcome is None else outcome.record,
        )

    @staticmethod
    def music_beats(cfg: SamplingConfig, *conditions: AudioCondition) -> Beats | None:
        """The beat times the in-loop projection gives the phase channel (one per condition,
        seconds from its first frame), or None where ``sampling.beat_phase`` is off."""
        if not (cfg.project_x0 and cfg.beat_phase):
            return None
        return tuple(np.asarray(c.beat_times, np.float64) for c in conditions)

    def condition_tensors(
        self, condition: AudioCondition, frames: int
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Normalised audio ``(1, D, frames)`` and context ``(1, E)`` (or None) on the model's
        device: the condition resampled to the motion frames. A model without
        audio input (``unet.audio_channels == 0``) gets None."""
        device = _device(self.denoiser)
        context = None
        if condition.context is not None and self.context_dim:
            context = torch.as_tensor(np.asarray(condition.context, np.float32))[None].to(device)
        if self.audio_channels == 0:
            return None, context
        features = np.asarray(condition.features, dtype=np.float32)
        if features.ndim != 2 or features.shape[1] != self.audio_channels:
            raise ShapeError(
                "audio features do not match the model's audio width",
                key="condition.features",
                expected=f"(T, {self.audio_channels})",
                found=features.shape,
            )
        audio = self.normalizer.normalize_audio(resample_time(features, frames))  # (F, D)
        audio_t = torch.as_tensor(np.ascontiguousarray(audio.T), dtype=torch.float32)[None]
        return audio_t.to(device), context

    @torch.no_grad()
    def draw(
        self,
        audio: torch.Tensor | None,
        context: torch.Tensor | None,
        seeds: list[int],
        frames: int,
        cfg: SamplingConfig,
        inpaint: Inpaint | None = None,
        tempo: float | None = None,
        span_frames: int | None = None,
        beats: Beats | None = None,
    ) -> np.ndarray:
        """Candidates for ``seeds`` by ``sampling.solver``, one generator each: physical
        ``(n, frames, 25)``.

        ``audio (1, D, F)``, ``context (1, E)``, ``inpaint`` are shared (tempo, beats:
        :meth:`x0_hook`).
        """
        generators = [torch.Generator().manual_seed(seed) for seed in seeds]
        x0 = self.diffusion.sample(
            self.denoiser,
            (len(seeds), MotionDim.CHANNELS, frames),
            audio=audio,
            generators=generators,
            steps=cfg.steps,
            eta=cfg.eta,
            guidance_scale=sampling_scales(cfg),
            clip=self.x0_hook(cfg, frames, span_frames or frames, tempo, beats),
            context=context,
            inpaint=inpaint,
            precision=self.precision,
            solver=cfg.solver,
        )
        physical = self.normalizer.denormalize_motion(x0.float().cpu())  # (n, 25, F)
        return np.ascontiguousarray(physical.numpy().transpose(0, 2, 1), dtype=np.float32)

    def x0_hook(
        self,
        cfg: SamplingConfig,
        grid: int,
        frames: int,
        tempo: float | None,
        beats: Beats | None = None,
    ) -> Clip | None:
        """The x0 clamp, then (``sampling.project_x0``) the contract projection at the draw
        grid's frame rate: ``grid`` frames spanning ``frames`` output frames at ``self.fps``,
        the phase channel on ``beats``' phase where given."""
        if not cfg.project_x0:
            return self.clip
        fps = self.fps * grid / frames
        return chain(self.clip, self.projection.normalised(grid, fps, tempo, beats))

    # ---------------------------------------------------------------- selection

    def _metrics(
        self,
        candidates: list[Candidate],
        best: Candidate,
        outcome: RefinementOutcome | None,
        timer: dict[str, float],
        total: float,
    ) -> GenerationMetrics:
        passed = [c for c in candidates if c.sanity.passed]
        scores = [c.score.total for c in passed if c.score is not None]
        refined = outcome is not None and outcome.record.accepted
        return GenerationMetrics(
            num_samples=len(candidates),
            sanity_pass_rate=len(passed) / len(candidates),
            selected_passed=best.sanity.passed,
            diffusion_time_s=timer["diffusion"],
            validation_time_s=timer["validation"],
            refinement_time_s=timer["refinement"],
            total_time_s=total,
            best_score=best.score.total if best.score is not None else 0.0,
            mean_score=float(np.mean(scores)) if scores else 0.0,
            refined_fraction=1.0 if refined else 0.0,
        )


def _device(module: torch.nn.Module) -> torch.device:
    param = next(module.parameters(), None)
    return param.device if param is not None else torch.device("cpu")
