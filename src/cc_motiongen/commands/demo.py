"""``cc-motiongen demo``: music made on the spot, motion from the bundled model, a report.

Needs no data: the built-in synthesiser (``data.synthetic.synth_music``) writes a short piece,
the same front end as for any song analyses it, and ``generate_song`` draws it phrase by phrase
with the bundled model. The candidate and step counts are chosen so the first run after install
finishes in well under a minute on a 2-core CPU, unless the settings (``--config``, the
environment) set ``sampling.num_candidates`` or ``sampling.steps``, which the demo honours as
every command does. The returned motion is decoded once, for ``dance.bvh``, ``dance.mp4`` and
the report's player alike (the report is rendered last). The whole folder (music, generation,
dance files, report) is staged and swapped in at the end, as every generation folder is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cc_motiongen.commands.options import (
    DEMO_OUT,
    ConfigOption,
    DemoOutOption,
    ModelOption,
    echo,
    settings_for,
)

if TYPE_CHECKING:
    from cc_motiongen.config import Settings

DEMO_SEED = 7
DEMO_TEMPO = 118.0
DEMO_SECONDS = 16.0
DEMO_CANDIDATES = 8
DEMO_STEPS = 20


def demo_command(
    out: DemoOutOption = DEMO_OUT,
    model: ModelOption = None,
    config: ConfigOption = None,
) -> None:
    """Make a piece of music, generate motion for it with the bundled model, write the report."""
    demo = run_demo(out, settings_for(config), model=model)
    echo(demo.message)
    echo(f"music:  {demo.music}")
    echo(f"report: {demo.report_html.resolve()}")
    echo(f"bvh:    {demo.bvh.resolve()}\nmp4:    {demo.mp4.resolve()}")


@dataclass(frozen=True)
class DemoResult:
    out: Path
    music: Path
    report_html: Path
    report_png: Path
    bvh: Path
    mp4: Path
    passed: bool
    message: str


def write_demo_music(out: Path, sample_rate: int) -> Path:
    """Synthesise the demo piece into ``out/music.wav`` (drums, bass, chords)."""
    import numpy as np
    import soundfile as sf

    from cc_motiongen.data.synthetic import synth_music

    audio, _ = synth_music(DEMO_SEED, DEMO_TEMPO, DEMO_SECONDS, sample_rate)
    path = out / "music.wav"
    sf.write(path, np.asarray(audio, dtype=np.float32), sample_rate, subtype="PCM_16")
    return path


def run_demo(
    out: str | Path,
    settings: Settings,
    *,
    model: str | Path | None = None,
    candidates: int | None = None,
    steps: int | None = None,
) -> DemoResult:
    """Make the music, generate with the bundled (or given) model, write the report.
    ``candidates`` / ``steps``: None takes the settings' value when they set one, else the
    demo's own (:data:`DEMO_CANDIDATES`, :data:`DEMO_STEPS`)."""
    from cc_motiongen.commands.generation import generate_and_decode, see_the_dance
    from cc_motiongen.inference.generation import GenerateOptions
    from cc_motiongen.output.folder import staged_generation

    out = Path(out)
    with staged_generation(out) as staging:
        music = write_demo_music(staging, settings.audio.sample_rate)
        options = GenerateOptions(
            model=model,
            num_candidates=_demo_value(settings, "num_candidates", candidates, DEMO_CANDIDATES),
            steps=_demo_value(settings, "steps", steps, DEMO_STEPS),
        )
        result, decoded = generate_and_decode(
            staging,
            settings,
            options,
            audio=music,
            report=False,
            staged=False,
            audio_as=out / music.name,
        )
        see_the_dance(  # the music is where it is staged, not yet where result.json says
            staging, decoded, bvh=staging / "dance.bvh", mp4=staging / "dance.mp4", music=music
        )
    return DemoResult(
        out=out,
        bvh=out / "dance.bvh",
        mp4=out / "dance.mp4",
        music=out / music.name,
        report_html=out / "report.html",
        report_png=out / "report.png",
        passed=result.best.sanity.passed,
        message=result.verdict.message,
    )


def _demo_value(settings: Settings, name: str, given: int | None, default: int) -> int:
    """``given``, else the settings' ``sampling.<name>`` when set explicitly, else ``default``."""
    if given is not None:
        return given
    if name in settings.sampling.model_fields_set:
        return int(getattr(settings.sampling, name))
    return default
