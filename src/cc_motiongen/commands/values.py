"""Strict numbers on the command line: typer callbacks that refuse NaN and infinities in every
float option, and frame rates outside :data:`MIN_FPS`..:data:`MAX_FPS`, with a
:class:`~cc_motiongen.errors.ConfigError` naming the option, what was expected and found (one
line, exit 2). The settings refuse the same values in every section (``config.sections``).
"""

from __future__ import annotations

import math

import typer

from cc_motiongen.errors import ConfigError

MIN_FPS, MAX_FPS = 1.0, 240.0  # the frame rates motion is drawn, written or rendered at


def _option(param: typer.CallbackParam) -> str:
    return (param.opts or [f"--{param.name}"])[0]


def finite(ctx: typer.Context, param: typer.CallbackParam, value: float | None) -> float | None:
    """A float option's value; NaN and infinities are refused."""
    if value is not None and not math.isfinite(value):
        raise ConfigError(
            "the option must be a finite number",
            key=_option(param),
            expected="a finite number",
            found=value,
        )
    return value


def frame_rate(ctx: typer.Context, param: typer.CallbackParam, value: float | None) -> float | None:
    """An ``--fps`` option's value: a finite rate in ``MIN_FPS..MAX_FPS``."""
    if value is not None and not (math.isfinite(value) and MIN_FPS <= value <= MAX_FPS):
        raise ConfigError(
            "the frame rate is out of range",
            key=_option(param),
            expected=f"{MIN_FPS:g} <= fps <= {MAX_FPS:g} frames per second",
            found=value,
        )
    return value
