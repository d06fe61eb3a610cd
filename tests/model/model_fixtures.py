"""Small model configs and generators shared by the model tests (imported by name: a module
named ``conftest`` is ambiguous when several test folders are collected together)."""

from __future__ import annotations

import ast
from pathlib import Path
from types import ModuleType

import torch

from cc_motiongen.config import UNetConfig

AUDIO = 12  # audio channels of the small test models


def small_unet_config(**overrides: object) -> UNetConfig:
    """A narrow U-Net; widths stay multiples of 32, the SIMD block (see docs/model.md)."""
    base = dict(
        audio_channels=AUDIO,
        base_channels=32,
        channel_mults=(1, 2),
        attention_levels=(1,),
        attention_heads=4,
        norm_groups=8,
        time_embed_dim=64,
    )
    base.update(overrides)
    return UNetConfig(**base)


def generators(seeds: list[int] | range) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(int(s)) for s in seeds]


def module_level_imports(module: ModuleType) -> set[str]:
    """Dotted names a module imports at run time (module level; TYPE_CHECKING blocks, which
    are annotations only, sit inside an ``if`` and are not counted)."""
    tree = ast.parse(Path(str(module.__file__)).read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def roots(names: set[str]) -> set[str]:
    """The top-level packages of dotted module names."""
    return {name.split(".")[0] for name in names}
