"""``cc-motiongen score``: the sanity checks, musicality and Beat Alignment Score of a motion file.

:func:`score_file` is the command's work: :func:`read_motion` and :func:`read_condition` read and
check the inputs (a float ``(F, 25)`` ``.npy``; a phrase's ``.audio.npz`` in a track folder, or
a song file featurized on the spot, both through ``data.condition``), :func:`evaluate` gives one
strict-JSON-safe dict, :func:`format_table` its text form.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cc_motiongen.commands.options import (
    AudioOption,
    ConfigOption,
    FeaturesOption,
    JsonOption,
    MotionFpsOption,
    echo,
    settings_for,
)
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.paths import check_input_file
from cc_motiongen.types import BeatAlignment, MotionDim, MusicalityScore, SanityReport

if TYPE_CHECKING:  # the CLI imports this module: the scorers only when the command runs
    import numpy as np

    from cc_motiongen.config import Settings
    from cc_motiongen.types import AudioCondition

MIN_FRAMES = 8


def read_motion(path: Path, settings: Settings) -> np.ndarray:
    """A checked float ``(F >= 8, 25)`` array from a ``.npy`` file (never unpickled)."""
    from cc_motiongen.data.safe_arrays import ArrayLimits, read_npy

    check_input_file(path, "motion file", expected="a float .npy of shape (F, 25)")
    limits = ArrayLimits(settings.data.max_array_elements, settings.data.max_npz_bytes)
    data = read_npy(path.read_bytes(), path, limits)
    if data.ndim != 2 or data.shape[1] != MotionDim.CHANNELS or data.shape[0] < MIN_FRAMES:
        raise ShapeError(
            f"motion must be (F, {MotionDim.CHANNELS}) with at least {MIN_FRAMES} frames",
            file=path,
            expected=f"(F >= {MIN_FRAMES}, {MotionDim.CHANNELS})",
            found=data.shape,
        )
    return data


def read_condition(
    features: Path | None, audio: Path | None, settings: Settings
) -> tuple[AudioCondition | None, float | None]:
    """The music to score against (or None) and the motion fps its track states (or None):
    a stored phrase, or a whole song file analysed on the spot."""
    if features is not None and audio is not None:
        raise ConfigError("give --features or --audio, not both", key="--features")
    if audio is not None:
        from cc_motiongen.data.condition import song_condition  # librosa: only when asked
        from cc_motiongen.data.features import analyze_audio

        return song_condition(analyze_audio(audio, settings.audio)), None
    if features is None:
        return None, None
    from cc_motiongen.data.condition import stored_phrase

    phrase = stored_phrase(features, settings)
    return phrase.to_condition(), phrase.motion_fps


def score_command(
    motion: Annotated[Path, typer.Argument(help="Motion latents, a float .npy of shape (F, 25).")],
    features: FeaturesOption = None,
    audio: AudioOption = None,
    fps: MotionFpsOption = None,
    as_json: JsonOption = False,
    config: ConfigOption = None,
) -> None:
    """Run the sanity checks and, with music, the musicality scorer on a motion file.

    Exits 0 whether or not the motion passes; only bad input is an error.
    """
    import json

    result = score_file(motion, settings_for(config), features=features, audio=audio, fps=fps)
    echo(json.dumps(result.to_json(), allow_nan=False) if as_json else format_table(result))


@dataclass(frozen=True)
class ScoreResult:
    """What ``score`` finds: the sanity report (values JSON-safe: :func:`json_float`), and with
    music and a finite motion its musicality and Beat Alignment Score (else None)."""

    sanity: SanityReport
    musicality: MusicalityScore | None = None
    beat_alignment: BeatAlignment | None = None

    def to_json(self) -> dict[str, object]:
        """``{"sanity": {"passed", "checks"}, "musicality", "beat_alignment"}`` (``--json``)."""
        checks = [asdict(c) for c in self.sanity.checks]
        return {
            "sanity": {"passed": self.sanity.passed, "checks": checks},
            "musicality": None if self.musicality is None else asdict(self.musicality),
            "beat_alignment": None if self.beat_alignment is None else asdict(self.beat_alignment),
        }


def score_file(
    motion: Path,
    settings: Settings,
    *,
    features: Path | None = None,
    audio: Path | None = None,
    fps: float | None = None,
) -> ScoreResult:
    """``cc-motiongen score``: read the motion and the music, :func:`evaluate` them. The motion
    fps is ``fps``, else the one the phrase's track states, else ``motion.fps``."""
    data = read_motion(motion, settings)
    condition, stated_fps = read_condition(features, audio, settings)
    rate = fps if fps is not None else (stated_fps or settings.motion.fps)
    return evaluate(data, rate, condition, settings)


def evaluate(
    motion: np.ndarray, fps: float, condition: AudioCondition | None, settings: Settings
) -> ScoreResult:
    """The sanity report, musicality and Beat Alignment Score; the last two are None without
    music or when the motion is not finite (the first check)."""
    from cc_motiongen.validation.beats import beat_alignment
    from cc_motiongen.validation.musicality import MusicalityScorer
    from cc_motiongen.validation.sanity import SanityChecker

    tempo = None if condition is None else condition.tempo
    report = SanityChecker(settings.sanity).check_batch(motion[None], fps, tempo)[0]
    checks = tuple(
        replace(c, value=json_float(c.value), threshold=json_float(c.threshold))
        for c in report.checks
    )
    sanity = SanityReport(report.passed, checks)
    if condition is None or report.checks[0].passed is False:
        return ScoreResult(sanity)
    score = MusicalityScorer(settings.musicality).score_batch(motion[None], fps, condition)[0]
    bas = beat_alignment(motion, fps, condition, settings.musicality.bas_sigma_s)
    return ScoreResult(sanity, score, bas)


def json_float(value: float | None) -> float | None:
    """A JSON-safe number: None and NaN become None (skipped), infinities the largest float."""
    if value is None or value != value:
        return None
    return max(min(value, sys.float_info.max), -sys.float_info.max)


def format_table(result: ScoreResult) -> str:
    """The text form of :func:`evaluate`'s result."""
    sanity = result.sanity
    verdict = "PASSED" if sanity.passed else "FAILED"
    lines = [f"sanity: {verdict}", f"  {'check':<24}{'result':<9}{'value':>12}{'threshold':>12}"]
    for c in sanity.checks:
        state = {True: "pass", False: "FAIL", None: "skipped"}[c.passed]
        value = "-" if c.value is None else f"{c.value:.4g}"
        lines.append(f"  {c.name:<24}{state:<9}{value:>12}{c.threshold:>12.4g}")
    music, bas = result.musicality, result.beat_alignment
    if music is None or bas is None:
        lines.append("musicality: not scored (no --features/--audio, or non-finite motion)")
        return "\n".join(lines)
    lines.append(f"musicality: total {music.total:.4f}, confidence {music.confidence:.3f}")
    lines += [f"  {name:<24}{value:.4f}" for name, value in music.components.items()]
    lines.append(
        f"  energy lag {music.energy_lag_s:+.3f} s, tension lag {music.tension_lag_s:+.3f} s"
    )
    lines.append(
        f"beat alignment score (sigma {bas.sigma_s:g} s, {bas.fps:g} fps): "
        f"music->motion {bas.music_to_motion:.4f}, motion->music {bas.motion_to_music:.4f}"
    )
    return "\n".join(lines)
