"""Command-line interface (typer): one command per verb.

Every command takes ``--config FILE``. Package errors are printed as one line and exit with
status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer
import typer._click as click  # the click that typer's commands are built on
import yaml

from cc_motiongen import __version__
from cc_motiongen.cli_options import (
    DEFAULT_BVH,
    DEFAULT_MP4,
    DEMO_OUT,
    AllOption,
    AudioDirOption,
    AudioOption,
    BvhOption,
    CountOption,
    DemoOutOption,
    DurationOption,
    EditOption,
    EtaOption,
    ExportOnlyOption,
    FeaturesOption,
    FromOption,
    GenerateCommand,
    GenerateOutOption,
    GuidanceOption,
    JsonOption,
    KeepChannelsOption,
    MaxCandidatesOption,
    MaxStepsOption,
    MinPassingOption,
    ModelOption,
    MotionFpsOption,
    Mp4Option,
    OffsetOption,
    PathOption,
    RefineOption,
    ResumeOption,
    SeedOption,
    SmokeOption,
    StepsOption,
    TakeFpsOption,
    ToOption,
    TrainDataOption,
    TrainOutOption,
    UnitScaleOption,
    check_tracks,
    dance_path,
)
from cc_motiongen.config import Settings, load_settings, settings_to_dict
from cc_motiongen.errors import CCMGError, ConfigError
from cc_motiongen.evaluation.command import evaluate_command
from cc_motiongen.paths import check_output_folder, check_output_place
from cc_motiongen.quick_exit import is_the_command, leave
from cc_motiongen.render.commands import export_command, render_command

app = typer.Typer(
    name="cc-motiongen",
    help="Generate motion from music: diffusion candidates, sanity checks, musicality ranking.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(help="Inspect the resolved configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")

ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", help="YAML or JSON settings file (else CCMG_CONFIG_FILE)."),
]
_DEBUG = {"on": False}


def settings_for(config: Path | None, **overrides: object) -> Settings:
    """Resolve settings for a command: file, environment, then explicit overrides."""
    return load_settings(config, **overrides)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cc-motiongen {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print version.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    """cc-motiongen: audio-conditioned latent motion diffusion."""
    _DEBUG["on"] = debug


@config_app.command("show")
def config_show(config: ConfigOption = None) -> None:
    """Print the fully resolved configuration as YAML."""
    settings = settings_for(config)
    typer.echo(yaml.safe_dump(settings_to_dict(settings), sort_keys=False).rstrip())


def main() -> None:
    """Console entry point: run the app, turning package errors into one clear line. When this
    process is the command (``cc-motiongen``, ``python -m cc_motiongen``) it then ends without
    the interpreter's teardown (:func:`cc_motiongen.quick_exit.leave`); called from another
    program (a test, a script) it raises ``SystemExit`` as ``sys.exit`` does."""
    debug = "--debug" in sys.argv
    try:
        try:
            app()  # standalone mode: usage errors are printed by typer and exit with status 2
        except CCMGError as exc:
            if debug:
                raise
            typer.echo(f"error: {exc}", err=True)
            sys.exit(2)
    except SystemExit as exc:  # typer ends every command with sys.exit
        if is_the_command():
            leave(exc.code)
        raise


# ---------------------------------------------------------------- commands
# Each command below is thin: it parses options, resolves settings and calls the module that
# does the work (imported inside the command so that --help stays fast).
# score, generate, report and demo: option types in cli_options.


@app.command("score")
def score(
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

    from cc_motiongen.validation.score_file import format_table, score_file

    result = score_file(motion, settings_for(config), features=features, audio=audio, fps=fps)
    typer.echo(json.dumps(result, allow_nan=False) if as_json else format_table(result))


@app.command("generate", cls=GenerateCommand)
def generate_command(
    out: GenerateOutOption,
    model: ModelOption = None,
    features: FeaturesOption = None,
    audio: AudioOption = None,
    candidates: CountOption = None,
    steps: StepsOption = None,
    guidance: GuidanceOption = None,
    eta: EtaOption = None,
    seed: SeedOption = None,
    all_candidates: AllOption = False,
    refine: RefineOption = None,
    min_passing: MinPassingOption = None,
    max_candidates: MaxCandidatesOption = None,
    config: ConfigOption = None,
    edit: EditOption = None,
    start: FromOption = None,
    end: ToOption = None,
    keep_channels: KeepChannelsOption = None,
    path: PathOption = None,
    audio_dir: AudioDirOption = None,
    bvh: BvhOption = None,
    mp4: Mp4Option = None,
) -> None:
    """Generate motion for a phrase (--features) or a whole song (--audio, phrase by phrase with
    continuity), or regenerate a stretch of an earlier song (--edit); write best.npy,
    candidates.npz, result.json and the report. Without --model the bundled model is used.
    With --audio-dir, every song of a folder (resumable; sharded over torchrun's ranks).
    --bvh / --mp4 also write the dance, decoded once for them and the report's player."""
    from cc_motiongen.inference.generation import edit_request, generate_to_folder, summary_lines

    options: dict[str, Any] = dict(
        model=model,
        store_all=all_candidates,
        refine=refine,
        num_candidates=candidates,
        steps=steps,
        guidance_scale=guidance,
        eta=eta,
        seed=seed,
        min_passing=min_passing,
        max_candidates=max_candidates,
    )
    if audio_dir is not None:  # a catalogue of songs: inference/catalogue.py
        if (bvh, mp4) != (None, None):
            raise ConfigError(
                "--bvh and --mp4 name one song's files: not with --audio-dir", key="--bvh/--mp4"
            )
        raise typer.Exit(
            _catalogue(audio_dir, out, settings_for(config), (features, audio, edit), options)
        )
    request = edit_request(edit, start, end, keep_channels, path)
    bvh_path = dance_path(out, bvh, DEFAULT_BVH, "--bvh")
    mp4_path = dance_path(out, mp4, DEFAULT_MP4, "--mp4")
    result = generate_to_folder(
        out,
        settings_for(config),
        features=features,
        audio=audio,
        edit=request,
        bvh=bvh_path,
        mp4=mp4_path,
        **options,
    )
    verdict, *lines = summary_lines(result, out, bvh=bvh_path, mp4=mp4_path)
    passed = result.metrics.selected_passed
    typer.echo(verdict if passed else f"warning: {verdict}", err=not passed)
    typer.echo("\n".join(lines))


def _catalogue(
    source: str, out: str, settings: Settings, given: tuple[object, ...], options: dict[str, Any]
) -> int:
    """``generate --audio-dir``: this rank's songs, the merged summary; the exit status."""
    from cc_motiongen.inference import catalogue
    from cc_motiongen.training.distributed import distributed

    catalogue.check_catalogue_options(*given)
    check_output_place(out)  # before any song
    with distributed(catalogue.group_config(settings), "cpu") as shard:  # gloo: barriers only
        outcomes = catalogue.run_catalogue(source, out, settings, shard, echo=typer.echo, **options)
    if shard.rank == 0:
        typer.echo(catalogue.catalogue_message(outcomes, out))
    return catalogue.exit_status(outcomes)


@app.command("report")
def report_command(
    out: Annotated[Path, typer.Argument(help="A folder written by `cc-motiongen generate`.")],
) -> None:
    """Re-render report.png and report.html of a generation folder from its files."""
    from cc_motiongen.report.render import render_report

    png, html_page = render_report(out)
    typer.echo(f"wrote {png} and {html_page}")


# ---------------------------------------------------------------- train


class _ResumeCommand(typer.core.TyperCommand):
    """``--resume`` takes an optional value: a bare ``--resume`` becomes ``--resume=latest``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        fixed = [
            "--resume=latest" if arg == "--resume" and args[i + 1 : i + 2] != ["auto"] else arg
            for i, arg in enumerate(args)
        ]
        return super().parse_args(ctx, fixed)


@app.command("train", cls=_ResumeCommand)
def train_command(
    out: TrainOutOption,
    data: TrainDataOption = None,
    config: ConfigOption = None,
    smoke: SmokeOption = False,
    resume: ResumeOption = None,
    max_steps: MaxStepsOption = None,
    export_only: ExportOnlyOption = False,
) -> None:
    """Train the denoiser on a corpus; SIGTERM saves a checkpoint and exits with status 143.

    Under torchrun (several processes) it trains with DDP; only rank 0 logs and writes.
    """
    from cc_motiongen.training.run import train_command as run_train

    overrides = {"run": {"max_steps": max_steps}} if max_steps is not None else {}
    settings = settings_for(config, **overrides)
    outcome = run_train(out, data, settings, smoke=smoke, resume=resume, export_only=export_only)
    if outcome.message is not None:
        typer.echo(outcome.message, err=outcome.to_stderr)
    if outcome.exit_code:
        raise typer.Exit(outcome.exit_code)


# ---------------------------------------------------------------- featurize, synth-data, encode-bvh


@app.command("featurize")
def featurize_command(
    audio_file: Annotated[Path, typer.Argument(help="A song: WAV, OGG, FLAC or MP3.")],
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write the track into.")],
    bars_per_phrase: Annotated[
        int | None,
        typer.Option("--bars-per-phrase", min=1, help="Bars per phrase [audio.bars_per_phrase]."),
    ] = None,
    track_id: Annotated[
        str | None, typer.Option("--track-id", help="Track id (default: from the file name).")
    ] = None,
    progress: Annotated[
        bool | None,
        typer.Option("--progress/--no-progress", help="Progress bar [long files only]."),
    ] = None,
    config: ConfigOption = None,
) -> None:
    """Featurize a song (163 channels), track its beats and bars, write its phrases (audio only)."""
    import json

    from cc_motiongen.data.features import featurize

    settings = settings_for(config)
    check_output_folder(out)
    folder = featurize(
        audio_file,
        out,
        settings.audio,
        track_id=track_id,
        bars_per_phrase=bars_per_phrase,
        progress=progress,
    )
    meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    typer.echo(
        f"wrote {folder}: {len(meta['phrases'])} phrases, tempo {meta['tempo']:.2f} bpm, "
        f"{settings.audio.feature_dim} channels at {settings.audio.fps:.2f} frames/s"
    )


@app.command("synth-data")
def synth_data_command(
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write.")],
    tracks: Annotated[int, typer.Option("--tracks", min=0, help="Synthesised tracks.")] = 64,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Corpus seed.")] = 0,
    duration: DurationOption = 30.0,
    wav: Annotated[
        bool, typer.Option("--wav", help="Also write each track's music as WAV.")
    ] = False,
    audio: Annotated[
        str | None, typer.Option("--audio", help="Real music (file, folder, gs://): add tracks.")
    ] = None,
    mocap: Annotated[
        Path | None, typer.Option("--mocap", help="With --audio: BVH takes re-timed to it.")
    ] = None,
    couplings: Annotated[
        int,
        typer.Option(
            "--couplings", min=1, help="With --audio: built-in dancers coupled to each file."
        ),
    ] = 1,
    config: ConfigOption = None,
) -> None:
    """Write the built-in corpus: synthesised music with motion latents coupled to it."""
    from cc_motiongen.data.synth_real import synth_real_command
    from cc_motiongen.data.synthetic import synth_corpus

    settings = settings_for(config)
    check_tracks(tracks, audio)
    check_output_folder(out)
    if audio is not None or mocap is not None:
        typer.echo(
            synth_real_command(audio, out, settings, seed=seed, mocap=mocap, couplings=couplings)
        )
    folders = synth_corpus(
        out,
        settings.audio,
        settings.motion,
        tracks=tracks,
        seed=seed,
        duration=duration,
        write_wav=wav,
    )
    typer.echo(f"wrote {len(folders)} tracks to {out}")


@app.command("encode-bvh")
def encode_bvh_command(
    files: Annotated[list[Path], typer.Argument(help="BVH motion-capture takes.")],
    out: Annotated[Path, typer.Option("--out", help="Corpus folder to write the tracks into.")],
    audio: Annotated[
        Path | None, typer.Option("--audio", help="A song to pair with the takes (training pairs).")
    ] = None,
    offset: OffsetOption = 0.0,
    fps: TakeFpsOption = 30.0,
    unit_scale: UnitScaleOption = None,
    bars_per_phrase: Annotated[
        int | None,
        typer.Option("--bars-per-phrase", min=1, help="Bars per phrase [audio.bars_per_phrase]."),
    ] = None,
    skeleton: Annotated[
        str,
        typer.Option(
            "--skeleton", help="Joint map: auto, cmu, cc_base or mixamo (auto: by the names)."
        ),
    ] = "auto",
    mirror: Annotated[
        bool, typer.Option("--mirror", help="Also write each take's left-right mirror.")
    ] = False,
    config: ConfigOption = None,
) -> None:
    """Encode BVH takes (any humanoid skeleton, retargeted onto CMU's) into 25-channel latents;
    with --audio, write them as music pairs."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.data.mocap import encode_bvh, read_take

    settings = settings_for(config)
    check_output_folder(out)
    song = analyze_audio(audio, settings.audio) if audio is not None else None
    for file in files:
        read = read_take(file, fps, skeleton, unit_scale)  # parsed once, mirrored or not
        for mirrored in (False, True) if mirror else (False,):
            folder = encode_bvh(
                file,
                out,
                audio=settings.audio,
                fps=fps,
                song=song,
                offset=offset,
                unit_scale=unit_scale,
                bars_per_phrase=bars_per_phrase,
                skeleton=skeleton,
                mirrored=mirrored,
                read=read,
            )
            typer.echo(f"wrote {folder}")
    if song is None:
        typer.echo(
            "note: motion-only tracks (no .audio.npz); pass --audio SONG to write training pairs"
        )


app.command("export")(export_command)  # bodies in render/commands.py
app.command("render")(render_command)

# ---------------------------------------------------------------- demo


app.command("evaluate")(evaluate_command)


@app.command("demo")
def demo_command(
    out: DemoOutOption = DEMO_OUT,
    model: ModelOption = None,
    config: ConfigOption = None,
) -> None:
    """Make a piece of music, generate motion for it with the bundled model, write the report."""
    from cc_motiongen.inference.demo import run_demo

    demo = run_demo(out, settings_for(config), model=model)
    typer.echo(demo.message)
    typer.echo(f"music:  {demo.music}")
    typer.echo(f"report: {demo.report_html.resolve()}")
    typer.echo(f"bvh:    {demo.bvh.resolve()}\nmp4:    {demo.mp4.resolve()}")
