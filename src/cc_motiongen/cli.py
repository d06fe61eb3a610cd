"""Command-line interface (typer): one command per verb, each in ``commands/``.

Every command takes ``--config FILE``. Package errors are printed as one line and exit with
status 2; ``--debug`` shows the traceback instead. Each command module imports the work it
calls inside the command, so that ``--help`` stays fast.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from cc_motiongen import __version__
from cc_motiongen.commands.data import encode_bvh_command, featurize_command, synth_data_command
from cc_motiongen.commands.demo import demo_command
from cc_motiongen.commands.evaluate import evaluate_command
from cc_motiongen.commands.generate import generate_command
from cc_motiongen.commands.options import ConfigOption, GenerateCommand, settings_for
from cc_motiongen.commands.render import export_command, render_command
from cc_motiongen.commands.report import report_command
from cc_motiongen.commands.score import score_command
from cc_motiongen.commands.train import ResumeCommand, train_command
from cc_motiongen.errors import CCMGError
from cc_motiongen.quick_exit import is_the_command, leave

app = typer.Typer(
    name="cc-motiongen",
    help="Generate motion from music: diffusion candidates, sanity checks, musicality ranking.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(help="Inspect the resolved configuration.", no_args_is_help=True)
app.add_typer(config_app, name="config")
_DEBUG = {"on": False}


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
    import yaml

    from cc_motiongen.config import settings_to_dict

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


app.command("score")(score_command)
app.command("generate", cls=GenerateCommand)(generate_command)
app.command("report")(report_command)
app.command("train", cls=ResumeCommand)(train_command)
app.command("featurize")(featurize_command)
app.command("synth-data")(synth_data_command)
app.command("encode-bvh")(encode_bvh_command)
app.command("export")(export_command)
app.command("render")(render_command)
app.command("evaluate")(evaluate_command)
app.command("demo")(demo_command)
