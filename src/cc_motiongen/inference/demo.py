"""``cc-motiongen demo``: music made on the spot, motion from the bundled model, a report.

Needs no data: the built-in synthesiser (``data.synthetic.synth_music``) writes a short piece,
the same front end as for any song analyses it, and ``generate_song`` draws it phrase by phrase
with the bundled model. The candidate and step counts are chosen so the first run after install
finishes in well under a minute on a 2-core CPU. The returned motion is decoded once, for
``dance.bvh``, ``dance.mp4`` and the report's player alike (the report is rendered last).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from cc_motiongen.config import Settings

DEMO_SEED = 7
DEMO_TEMPO = 118.0
DEMO_SECONDS = 16.0
DEMO_CANDIDATES = 8
DEMO_STEPS = 20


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
    candidates: int = DEMO_CANDIDATES,
    steps: int = DEMO_STEPS,
) -> DemoResult:
    """Make the music, generate with the bundled (or given) model, write the report."""
    from cc_motiongen.inference.generation import generate_to_folder

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    music = write_demo_music(out, settings.audio.sample_rate)
    result = generate_to_folder(
        out,
        settings,
        model=model,
        audio=music,
        num_candidates=candidates,
        steps=steps,
        bvh=out / "dance.bvh",
        mp4=out / "dance.mp4",
    )
    bvh, mp4 = out / "dance.bvh", out / "dance.mp4"
    return DemoResult(
        out=out,
        bvh=bvh,
        mp4=mp4,
        music=music,
        report_html=out / "report.html",
        report_png=out / "report.png",
        passed=result.best.sanity.passed,
        message=result.verdict.message,
    )
