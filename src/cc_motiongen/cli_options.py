"""Typer option declarations of the commands that read music and draw motion (``score``,
``generate``, ``demo``) and of ``train``: one name, one help text per option, so the commands
stay short."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

FeaturesOption = Annotated[
    Path | None,
    typer.Option(
        "--features",
        help="A <phrase_id>.audio.npz of the on-disk format; its track's metadata gives tempo, "
        "beats and motion fps.",
    ),
]
AudioOption = Annotated[
    Path | None,
    typer.Option("--audio", help="A song file (WAV/OGG/FLAC/MP3) to featurize first."),
]
MotionFpsOption = Annotated[
    float | None,
    typer.Option("--fps", help="Motion frame rate (default: the track's motion_fps, else 30)."),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one strict JSON object.")]

ModelOption = Annotated[
    Path | None,
    typer.Option(
        "--model",
        help="Exported model folder (RUN/model/) or a run folder (default: the bundled model).",
    ),
]
CountOption = Annotated[
    int | None, typer.Option("--candidates", help="Candidates N (default sampling.num_candidates).")
]
StepsOption = Annotated[
    int | None, typer.Option("--steps", help="DDIM steps (default sampling.steps).")
]
GuidanceOption = Annotated[
    float | None,
    typer.Option("--guidance", help="Guidance scale (default sampling.guidance_scale)."),
]
EtaOption = Annotated[float | None, typer.Option("--eta", help="DDIM eta (default sampling.eta).")]
SeedOption = Annotated[
    int | None, typer.Option("--seed", help="Base seed; candidate k uses seed + k.")
]
AllOption = Annotated[
    bool, typer.Option("--all", help="Keep every candidate's motion in candidates.npz.")
]
RefineOption = Annotated[
    bool | None,
    typer.Option("--refine/--no-refine", help="Proximal refinement (default refine.enabled)."),
]
MinPassingOption = Annotated[
    int | None, typer.Option("--min-passing", help="Adaptive: stop once K candidates pass.")
]
MaxCandidatesOption = Annotated[
    int | None, typer.Option("--max-candidates", help="Adaptive: draw at most M in all.")
]

DEMO_OUT = Path("demo-out")
DemoOutOption = Annotated[Path, typer.Option("--out", help="Folder for the music and the report.")]

# ---------------------------------------------------------------- generate --edit (issue 19)
EditOption = Annotated[
    Path | None,
    typer.Option(
        "--edit",
        help="An earlier generation folder of the same --audio: regenerate only --from..--to "
        "of it (read, never changed; the edit goes to --out).",
    ),
]
FromOption = Annotated[
    float | None, typer.Option("--from", help="Start of the stretch to edit, seconds.")
]
ToOption = Annotated[
    float | None, typer.Option("--to", help="End of the stretch to edit, seconds (exclusive).")
]
KeepChannelsOption = Annotated[
    str | None,
    typer.Option(
        "--keep-channels",
        help="Comma-separated MotionDim groups held inside the stretch (e.g. position,quaternion).",
    ),
]
PathOption = Annotated[
    Path | None,
    typer.Option("--path", help="A root path (F, 3) .npy the stretch follows (with --edit)."),
]

# ---------------------------------------------------------------- generate --audio-dir (issue 20)
GenerateOutOption = Annotated[
    str,
    typer.Option(
        "--out",
        help="Folder for best.npy, candidates.npz, ...; with --audio-dir one folder per song "
        "and summary.json, in a folder or gs://BUCKET/PREFIX.",
    ),
]
AudioDirOption = Annotated[
    str | None,
    typer.Option(
        "--audio-dir",
        help="A folder or gs:// prefix of songs: generate each into OUT/<song name>; songs "
        "already complete are skipped; under torchrun the ranks share the songs.",
    ),
]

# ---------------------------------------------------------------- generate --bvh / --mp4
DEFAULT_BVH, DEFAULT_MP4 = "dance.bvh", "dance.mp4"  # inside --out when given without a path
BvhOption = Annotated[
    str | None,
    typer.Option(
        "--bvh",
        help="Also write the dance as BVH: PATH, or OUT/dance.bvh without one (the same file as "
        "`export OUT --bvh`, from the decoding the report's player shows).",
    ),
]
Mp4Option = Annotated[
    str | None,
    typer.Option(
        "--mp4",
        help="Also write the MP4 with the music: PATH, or OUT/dance.mp4 without one (as "
        "`render OUT --mp4`).",
    ),
]


def dance_path(out: str, given: str | None, default: str) -> Path | None:
    """Where ``--bvh`` / ``--mp4`` write: None when not given, ``OUT/default`` when given
    without a path, else the path given."""
    if given is None:
        return None
    return Path(given) if given else Path(out) / default


# ---------------------------------------------------------------- train (issue 7)
TrainOutOption = Annotated[
    str,
    typer.Option(
        "--out",
        help="Run folder (checkpoints, model, logs), or gs://BUCKET/PREFIX to keep the run "
        "in a bucket (also: cloud.gcs_bucket / gcs_prefix mirror a local folder).",
    ),
]
TrainDataOption = Annotated[
    str | None, typer.Option("--data", help="Corpus folder or gs://bucket/prefix.")
]
SmokeOption = Annotated[
    bool, typer.Option("--smoke", help="Tiny model, a few steps, then a sampling check.")
]
ResumeOption = Annotated[
    str | None,
    typer.Option(
        "--resume",
        help="Continue from the latest valid checkpoint (an error when there is none); "
        "'--resume auto' continues when there is one and starts fresh otherwise.",
    ),
]
MaxStepsOption = Annotated[
    int | None, typer.Option("--max-steps", min=1, help="Optimizer steps (run.max_steps).")
]
ExportOnlyOption = Annotated[
    bool, typer.Option("--export-only", help="Only write RUN/model from the latest checkpoint.")
]
