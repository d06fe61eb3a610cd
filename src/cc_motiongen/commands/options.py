"""What the commands share: the typer option declarations (one name, one help text per option,
so the commands stay short), ``--config`` and the settings it resolves, and printing."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer
import typer._click as click  # the click that typer's commands are built on

from cc_motiongen.commands.values import finite, frame_rate
from cc_motiongen.errors import ConfigError
from cc_motiongen.paths import check_output_file

if TYPE_CHECKING:
    from cc_motiongen.config import Settings
    from cc_motiongen.config.settings import Override

echo = typer.echo  # every command prints through typer (stdout, or stderr with err=True)

ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", help="YAML or JSON settings file (else CCMG_CONFIG_FILE)."),
]


def settings_for(config: Path | None, **overrides: Override) -> Settings:
    """Resolve settings for a command: file, environment, then explicit overrides."""
    from cc_motiongen.config import load_settings

    return load_settings(config, **overrides)


def exit_with(code: int) -> NoReturn:
    """End the command with exit status ``code``."""
    raise typer.Exit(code)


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
    typer.Option(
        "--fps",
        callback=frame_rate,
        help="Motion frame rate (default: the track's motion_fps, else 30).",
    ),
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
    typer.Option(
        "--guidance", callback=finite, help="Guidance scale (default sampling.guidance_scale)."
    ),
]
EtaOption = Annotated[
    float | None,
    typer.Option("--eta", callback=finite, help="DDIM eta (default sampling.eta)."),
]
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

# ---------------------------------------------------------------- generate --edit
EditOption = Annotated[
    Path | None,
    typer.Option(
        "--edit",
        help="An earlier generation folder of the same --audio: regenerate only --from..--to "
        "of it (read, never changed; the edit goes to --out).",
    ),
]
FromOption = Annotated[
    float | None,
    typer.Option("--from", callback=finite, help="Start of the stretch to edit, seconds."),
]
ToOption = Annotated[
    float | None,
    typer.Option("--to", callback=finite, help="End of the stretch to edit, seconds (exclusive)."),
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

# ---------------------------------------------------------------- generate --audio-dir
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


class GenerateCommand(typer.core.TyperCommand):
    """``--bvh`` and ``--mp4`` take an optional path: bare, they become ``--bvh=`` (into OUT)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        fixed = [
            f"{arg}="
            if arg in ("--bvh", "--mp4") and (i + 1 == len(args) or args[i + 1].startswith("-"))
            else arg
            for i, arg in enumerate(args)
        ]
        return super().parse_args(ctx, fixed)


def dance_path(out: str, given: str | None, default: str, key: str) -> Path | None:
    """Where ``--bvh`` / ``--mp4`` write: None when not given, ``OUT/default`` when given
    without a path, else the path given: directly inside OUT as it is (OUT may not exist yet),
    elsewhere checked before any work (``paths``)."""
    if given is None:
        return None
    if not given:
        return Path(out) / default
    path = Path(given)
    if path.parent.resolve() == Path(out).resolve() and not path.is_dir():
        return path  # into the generation folder, which generate makes (staged, then swapped in)
    return check_output_file(path, key)


# ---------------------------------------------------------------- train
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

# ---------------------------------------------------------------- synth-data, encode-bvh


def check_tracks(tracks: int, audio: str | None) -> None:
    """``synth-data --tracks 0`` writes real-music tracks only: without ``--audio``, nothing."""
    if tracks == 0 and audio is None:
        raise ConfigError(
            "--tracks 0 writes nothing without --audio",
            key="--tracks",
            expected=">= 1, or 0 with --audio MUSIC",
            found=tracks,
        )


DurationOption = Annotated[
    float,
    typer.Option("--duration", min=4.0, callback=finite, help="Approximate seconds per track."),
]
OffsetOption = Annotated[
    float,
    typer.Option(
        "--offset", callback=finite, help="Song time (s) at which each take's first frame plays."
    ),
]
TakeFpsOption = Annotated[
    float, typer.Option("--fps", callback=frame_rate, help="Motion frames per second, 1-240.")
]
UnitScaleOption = Annotated[
    float | None,
    typer.Option(
        "--unit-scale", min=0.0, callback=finite, help="Metres per BVH unit (default: detected)."
    ),
]
