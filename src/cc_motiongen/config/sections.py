"""The configuration sections: one frozen model per subsystem, handed down by section.

Every section is a frozen pydantic model with ``extra="forbid"``, so a typo at any depth is an
error. A component receives its own section, never the whole settings object. Widths default to
their constants (``MotionDim.CHANNELS``, ``AudioFeatures.CHANNELS`` in :mod:`cc_motiongen.types`).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from cc_motiongen.config.strict import Section
from cc_motiongen.types import AudioFeatures, MotionDim

MEL_BANDS = 128
CHROMA_BANDS = 12
MFCC_COEFFS = 20
BASE_SCALAR_SERIES = 3  # rms, spectral centroid, onset strength

Device = Literal["auto", "cpu", "cuda", "mps"]
# One vocabulary for training and sampling; cc_motiongen.device says what each means on a device.
Precision = Literal["float32", "bfloat16", "float16", "auto"]


class MotionConfig(Section):
    channels: int = Field(MotionDim.CHANNELS, gt=0, description="motion latent channels")
    fps: float = Field(30.0, gt=0, description="motion frames per second")


class AudioConfig(Section):
    sample_rate: int = Field(22050, gt=0)
    hop_length: int = Field(512, gt=0)
    n_fft: int = Field(2048, gt=0)
    n_mels: int = Field(MEL_BANDS, gt=0)
    n_chroma: int = Field(CHROMA_BANDS, gt=0)
    n_mfcc: int = Field(MFCC_COEFFS, gt=0)
    include_zcr: bool = False
    feature_dim: int = Field(
        AudioFeatures.CHANNELS, gt=0, description="stacked width; must match the bands above"
    )
    beat_hop_length: int = Field(128, gt=0, description="finer hop used for beat tracking only")
    beat_tightness: float = Field(
        800.0, gt=0, description="librosa beat_track tightness; 100 follows syncopation"
    )
    start_bpm: float = Field(120.0, gt=0)
    min_bpm: float = Field(60.0, gt=0)
    max_bpm: float = Field(200.0, gt=0)
    bars_per_phrase: int = Field(4, gt=0)
    beats_per_bar: int = Field(4, gt=0)
    min_duration_s: float = Field(1.0, gt=0)
    silence_rms: float = Field(1e-4, gt=0)
    beat_n_fft: int = Field(1024, gt=0, description="window of the beat-tracking onset envelope")
    beat_latency_s: float = Field(
        0.01, ge=0, description="subtracted from tracked beat times (onset-envelope delay)"
    )
    prefer_min_bpm: float = Field(80.0, gt=0, description="tempo octave preferred when ambiguous")
    prefer_max_bpm: float = Field(160.0, gt=0)
    octave_margin: float = Field(0.03, ge=0, lt=0.5, description="slack of the preferred range")
    octave_min_strength: float = Field(
        1.5, gt=0, description="onset strength of added beats (x mean) that makes a faster octave"
    )
    octave_tie_ratio: float = Field(
        0.75, gt=0, description="added/existing beat strength needed to pick the faster of two"
    )
    downbeat_low_mels: int = Field(16, gt=0, description="low mel bands of the downbeat onset")
    min_phrase_s: float = Field(0.5, ge=0, description="shorter lead-ins/tails are merged")
    min_beat_confidence: float = Field(
        0.06, ge=0, le=1, description="below: no steady beat (music 0.085+, noise <= 0.042)"
    )
    min_onset_db: float = Field(
        0.3, ge=0, description="mean onset strength (dB) below: no onsets, no beat (tones 0.16-)"
    )
    progress_min_s: float = Field(60.0, ge=0, description="show a progress bar above this length")

    @property
    def fps(self) -> float:
        """Audio feature frames per second."""
        return self.sample_rate / self.hop_length

    @property
    def scalar_series(self) -> int:
        return BASE_SCALAR_SERIES + int(self.include_zcr)

    @model_validator(mode="after")
    def _check_width(self) -> AudioConfig:
        expected = self.n_mels + self.n_chroma + self.n_mfcc + self.scalar_series
        if self.feature_dim != expected:
            raise ValueError(
                f"audio.feature_dim is {self.feature_dim} but n_mels + n_chroma + n_mfcc + "
                f"scalar series = {self.n_mels} + {self.n_chroma} + {self.n_mfcc} + "
                f"{self.scalar_series} = {expected}"
            )
        if self.min_bpm >= self.max_bpm:
            raise ValueError(f"audio.min_bpm ({self.min_bpm}) must be below max_bpm")
        if self.prefer_min_bpm >= self.prefer_max_bpm:
            raise ValueError(
                f"audio.prefer_min_bpm ({self.prefer_min_bpm}) must be below "
                f"prefer_max_bpm ({self.prefer_max_bpm})"
            )
        if self.downbeat_low_mels > self.n_mels:
            raise ValueError(
                f"audio.downbeat_low_mels ({self.downbeat_low_mels}) exceeds n_mels ({self.n_mels})"
            )
        return self


class DiffusionConfig(Section):
    timesteps: int = Field(1000, gt=1, description="training diffusion steps")
    schedule: Literal["linear", "cosine"] = "cosine"
    prediction: Literal["eps", "x0", "v"] = "eps"
    beta_start: float = Field(1e-4, gt=0, lt=1)
    beta_end: float = Field(0.02, gt=0, lt=1)
    cosine_s: float = Field(0.008, ge=0)
    clip_x0: bool = True
    clip_value: float | None = Field(
        None, gt=0, description="x0 clamp in physical units; None uses sanity.max_abs"
    )
    timestep_spacing: Literal["leading", "trailing"] = Field(
        "leading", description="sampling's timesteps, named as in diffusers (docs/model.md)"
    )

    @model_validator(mode="after")
    def _check_betas(self) -> DiffusionConfig:
        if self.beta_start >= self.beta_end:
            raise ValueError(f"diffusion.beta_start ({self.beta_start}) must be < beta_end")
        return self


class UNetConfig(Section):
    motion_channels: int = Field(
        MotionDim.CHANNELS, gt=0, description="input and output width (= motion.channels)"
    )
    audio_channels: int = Field(
        AudioFeatures.CHANNELS, ge=0, description="audio condition width the model takes"
    )
    base_channels: int = Field(128, gt=0, description="level-0 width; docs/model.md")
    channel_mults: tuple[int, ...] = (1, 1, 2)
    num_res_blocks: int = Field(1, gt=0)
    attention_levels: tuple[int, ...] = (2,)
    attention_heads: int = Field(4, gt=0)
    kernel_size: int = Field(3, gt=0, description="temporal kernel; docs/model.md")
    norm_groups: int = Field(8, gt=0)
    dropout: float = Field(0.0, ge=0, lt=1)
    time_embed_dim: int = Field(256, gt=0)
    context_dim: int = Field(0, ge=0, description="0 disables context FiLM")
    conditioner: Literal["concat", "conv", "none"] = Field(
        "concat", description="raw audio concatenated, the learned conv encoder, or no audio"
    )
    conditioner_channels: int = Field(64, gt=0)
    conditioner_layers: int = Field(2, gt=0)
    context_history: int = Field(8, gt=0, description="phrase embeddings the context attends to")
    context_layers: int = Field(2, gt=0)
    context_heads: int = Field(4, gt=0)
    num_styles: int = Field(16, ge=0, description="style ids of the context (0: none)")
    num_sections: int = Field(8, ge=0, description="section ids of the context (0: none)")
    history_context: bool = Field(
        False,
        description="the denoiser owns a ContextTransformer over the song's phrase history "
        "(docs/context.md); needs context_dim > 0",
    )

    def level_width(self, level: int) -> int:
        return self.base_channels * self.channel_mults[level]

    @model_validator(mode="after")
    def _check_levels(self) -> UNetConfig:
        if self.kernel_size % 2 == 0:
            raise ValueError(f"unet.kernel_size must be odd, found {self.kernel_size}")
        for level in self.attention_levels:
            if not 0 <= level < len(self.channel_mults):
                raise ValueError(
                    f"unet.attention_levels has level {level}; levels are "
                    f"0..{len(self.channel_mults) - 1}"
                )
            width = self.level_width(level)
            if width % self.attention_heads:
                raise ValueError(
                    f"unet.attention_heads={self.attention_heads} does not divide the width "
                    f"{width} at attention level {level}"
                )
        if self.history_context and not self.context_dim:
            raise ValueError("unet.history_context needs unet.context_dim > 0")
        if self.context_dim and self.context_dim % self.context_heads:
            raise ValueError(
                f"unet.context_heads={self.context_heads} does not divide "
                f"unet.context_dim={self.context_dim}"
            )
        for level in range(len(self.channel_mults)):
            width = self.level_width(level)
            if width % self.norm_groups:
                raise ValueError(
                    f"unet.norm_groups={self.norm_groups} does not divide width {width} "
                    f"at level {level}"
                )
        return self


class SanityConfig(Section):
    """Thresholds of the plausibility checks, calibrated on ground truth.

    Built-in corpus (667 phrases at 24/30/60 fps) and encoded CMU mocap (24/30/60/120 fps, and
    paired with real music): the largest ground-truth value times 1.5, rounded up to two digits;
    checks that ground truth meets exactly (float32 rounding) get a stated absolute allowance.
    ``python benchmarks/bench_validation.py --calibrate`` re-measures; see docs/selection.md.
    """

    max_abs: float = Field(19.0, gt=0, description="global |value| bound; ground truth 12.5")
    jerk_max: float = Field(430.0, gt=0, description="m/s^3; ground truth 283")
    jerk_percentile: float = Field(290.0, gt=0, description="m/s^3; ground truth 189")
    jerk_quantile: float = Field(99.0, gt=0, le=100)
    quat_norm_tol: float = Field(0.01, gt=0, description="ground truth 1.2e-7")
    quat_max_angle_deg: float = Field(
        29.0, gt=0, description="largest rotation per frame (24-120 fps); ground truth 18.9"
    )
    phase_tol: float = Field(0.01, gt=0, description="ground truth 0")
    phase_backward_tol: float = Field(0.01, gt=0, description="ground truth 0")
    phase_wrap_min: float = Field(0.5, gt=0, lt=1, description="a drop this large is a wrap")
    phase_rate_tol: float = Field(0.04, gt=0, description="relative to tempo / 60; GT 0.026")
    velocity_rel_tol: float = Field(0.05, gt=0, description="ground truth 3e-5")
    check_acceleration: bool = True
    acceleration_rel_tol: float = Field(0.1, gt=0, description="ground truth 2e-6")
    coherence_floor: float = Field(0.05, gt=0, description="absolute floor of relative errors")
    tension_tol: float = Field(0.01, gt=0, description="outside [0, 1]; ground truth 0")
    momentum_tol: float = Field(0.01, gt=0, description="m^2/s^2 below 0; ground truth 0")
    stability_tol: float = Field(0.01, gt=0, description="outside [0, 1]; ground truth 0")
    curvature_max: float = Field(
        19.0, gt=0, description="largest |curvature|, 1/m; ground truth 12.4"
    )


class MusicalityConfig(Section):
    w_beat_alignment: float = Field(0.3, ge=0)
    w_onset_alignment: float = Field(0.1, ge=0)
    w_energy_match: float = Field(0.2, ge=0)
    w_phrase_landing: float = Field(0.15, ge=0)
    w_momentum_continuity: float = Field(0.1, ge=0)
    w_tension_arc: float = Field(0.15, ge=0)
    beat_tolerance: float = Field(0.2, gt=0, description="fraction of the beat period")
    max_lag_s: float = Field(0.3, ge=0)
    landing_tolerance: float = Field(0.25, gt=0, description="fraction of the beat period")
    bas_sigma_s: float = Field(0.1, gt=0, description="Beat Alignment Score sigma, seconds")
    flat_audio_std: float = Field(
        0.05, gt=0, description="relative spread of RMS/centroid below which audio is constant"
    )
    accent_window: float = Field(
        0.25, gt=0, description="accent peak half-window, fraction of the beat period"
    )
    accent_prominence: float = Field(
        0.5, ge=0, description="accent rise above its window's minimum, in clip std units"
    )
    missing_beats_confidence: float = Field(0.5, ge=0, le=1)
    missing_bars_confidence: float = Field(0.75, ge=0, le=1)


class TrainingConfig(Section):
    """What is trained and how it is optimised; the checkpoint keeps it across a resume."""

    lr: float = Field(2e-4, gt=0)
    weight_decay: float = Field(0.01, ge=0)
    betas: tuple[float, float] = (0.9, 0.999)
    batch_size: int = Field(32, gt=0)
    grad_accum: int = Field(1, gt=0)
    warmup_steps: int = Field(200, ge=0)
    grad_clip: float = Field(1.0, gt=0)
    cond_dropout: float = Field(0.1, ge=0, le=1)
    ema_decay: float = Field(0.999, ge=0, lt=1)
    precision: Precision = Field(
        "float32", description="autocast of the forward; auto: fastest native (docs/training.md)"
    )
    seed: int = 0
    loss_velocity: float = Field(0.0, ge=0)
    loss_acceleration: float = Field(0.0, ge=0)
    loss_quat_norm: float = Field(0.0, ge=0)
    loss_phase_range: float = Field(0.0, ge=0)
    # history context (unet.history_context; docs/context.md)
    context_dropout: float = Field(0.1, ge=0, le=1, description="whole context -> none token")
    context_corrupt: float = Field(
        0.5, ge=0, le=1, description="share of history phrases given a jittered summary"
    )
    context_corrupt_std: float = Field(
        0.3, ge=0, description="jitter of a corrupted history summary, normalised units"
    )
    context_label_dropout: float = Field(
        0.5, ge=0, le=1, description="style and section ids each dropped (audio has none)"
    )


class RunConfig(Section):
    """How long and how often this invocation trains; a resume takes these from the new call."""

    max_steps: int = Field(20000, gt=0)
    epochs: int | None = Field(None, gt=0)
    checkpoint_every: int = Field(500, gt=0)
    keep_last: int = Field(3, ge=2)
    log_every: int = Field(10, gt=0)
    val_every: int = Field(250, gt=0)
    sample_every: int = Field(1000, gt=0)
    num_workers: int = Field(0, ge=0, description="data-loader worker processes")


class CloudConfig(Section):
    """Where a run is mirrored in a bucket (training/cloud.py)."""

    gcs_bucket: str | None = None
    gcs_prefix: str = "cc-motiongen"


class DistributedConfig(Section):
    """torchrun process group (distributed.py)."""

    timeout_s: float = Field(300.0, gt=0, description="bound of every collective")


class SamplingConfig(Section):
    num_candidates: int = Field(16, gt=0)
    steps: int = Field(20, gt=0)
    guidance_scale: float = Field(2.5, ge=0)
    style_guidance_scale: float = Field(
        1.0, ge=0, description="most guidance of tension, momentum, stability (docs/model.md)"
    )
    eta: float = Field(0.0, ge=0, le=1)
    seed: int = 0
    max_batch: int = Field(16, gt=0)
    precision: Precision = Field(
        "float32", description="autocast of the denoiser; auto: fastest native (docs/model.md)"
    )
    return_all: bool = False
    min_passing: int | None = Field(None, gt=0)
    max_candidates: int | None = Field(None, gt=0)
    overlap_frames: int = Field(8, ge=0, description="frames carried across phrase seams")
    song_schedule: Literal["in_order", "two_pass"] = Field(
        "in_order",
        description="a song's phrases in order, or even then odd in batches (docs/inference.md)",
    )
    project_x0: bool = Field(
        True,
        description="project every x0 estimate onto the latent contract (model/projection.py); "
        "false restores the clamp-only sampler bit for bit",
    )
    beat_phase: bool = Field(
        True,
        description="with project_x0, the phase channel is projected onto the music's own "
        "beat phase (0 on each detected beat; docs/inference.md); false keeps the model's",
    )
    frame_grid: Literal["model", "native"] = Field(
        "model",
        description="draw on the model's training grid (data.target_frames per phrase) and "
        "resample to motion.fps, or draw at motion.fps directly",
    )
    solver: Literal["ddim", "dpmpp_2m"] = Field(
        "ddim", description="reverse-process solver over sampling.steps (docs/inference.md)"
    )


class RefineConfig(Section):
    """Proximal refinement of the selected candidate (docs/inference.md)."""

    enabled: bool = True
    when: Literal["failing", "always"] = Field(
        "failing", description="failing: only when no candidate passed; always: the passing too"
    )
    smooth: bool = Field(
        True,
        description="first stage: least Gaussian smoothing meeting the jerk bound, "
        "phase locked to the tempo",
    )
    attempts: int = Field(
        4,
        gt=0,
        description="when none passes, refine this many (best first); keep the most musical",
    )
    steps: int = Field(50, gt=0, description="L-BFGS iterations at most")
    proximity: float = Field(1.0, ge=0, description="weight of the distance to the sample")
    score_margin: float = Field(
        0.02, ge=0, description="largest musicality drop a kept refinement may cost"
    )


class DataConfig(Section):
    target_frames: int = Field(256, ge=16)
    cache: Literal["auto", "none", "memory", "disk"] = Field(
        "auto", description="auto: memory when the prepared phrases fit cache_memory_mb, else disk"
    )
    cache_dir: str | None = None
    cache_memory_mb: float = Field(
        512.0, gt=0, description="data.cache auto: the most prepared phrases kept in memory (MB)"
    )
    prefetch: int = Field(
        2, ge=0, le=64, description="batches decoded ahead in a thread (disk/none, no workers)"
    )
    split: Literal["track", "random"] = "track"
    val_fraction: float = Field(0.1, ge=0, lt=1)
    split_seed: int = 0
    max_error_fraction: float = Field(0.05, ge=0, le=1)
    duration_tolerance_s: float = Field(0.25, ge=0)
    max_npz_bytes: int = Field(256 * 2**20, gt=0)
    max_array_elements: int = Field(64 * 2**20, gt=0)
    time_stretch: float = Field(0.0, ge=0, lt=0.5, description="max relative stretch; 0 = off")
    motion_noise_std: float = Field(0.0, ge=0)
    energy_scale: float = Field(0.0, ge=0, lt=1, description="max relative energy gain; 0 = off")
    mel_scale: Literal["db", "power"] = Field("db", description="how mel is stored on disk")
    energy_mfcc0: bool = Field(True, description="energy scaling also shifts MFCC 0 (dB mel DCT)")
    max_metadata_bytes: int = Field(16 * 2**20, gt=0)
    norm_min_std: float = Field(1e-6, gt=0, description="channels with a smaller std keep std 1")
    phrase_frame: Literal["floor", "world"] = Field(
        "world",
        description="floor: each training phrase in the floor frame of its first frame (root at "
        "the origin facing +z, data/floor_frame.py); world: as stored",
    )
