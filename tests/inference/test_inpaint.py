"""Inpainting on the draw grid (inference/inpaint.py): the known blocks of a song's seams land
on the grid frames they cover, first and last frame included. With the tiny model trained on the
built-in corpus (its real normaliser and draw grid)."""

from __future__ import annotations

import math

import numpy as np
import torch

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import load_settings
from cc_motiongen.inference.inpaint import seam_inpaint
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import MotionDim
from tiny_model import TinyRun


def tiny_sampler(tiny_run: TinyRun) -> SpeculativeSampler:
    return SpeculativeSampler.from_model(load_model(tiny_run.model), load_settings())


def test_seam_inpaint_left_block_on_the_grid(tiny_run: TinyRun) -> None:
    """The left block alone: grid frames 0 .. ceil((L - 1) G / F) hold it (its last frame
    included), the rest are free; a right block at frame a from floor(a G / F) to the end."""
    sampler = tiny_sampler(tiny_run)
    block = np.random.default_rng(0).normal(size=(8, MotionDim.CHANNELS)).astype(np.float32)
    values, mask = seam_inpaint(sampler, 120, block, tempo=None) or (None, None)
    grid = sampler.draw_frames(120)
    assert values is not None and mask is not None
    assert values.shape == (1, MotionDim.CHANNELS, grid) and mask.shape == (1, 1, grid)
    known = math.ceil(7 * grid / 120) + 1
    assert mask[0, 0].tolist() == [1.0] * known + [0.0] * (grid - known)
    last = sampler.normalizer.normalize_motion(block[-1:])[0, :3]  # the seam's own frame
    np.testing.assert_allclose(values[0, :3, known - 1].numpy(), last, atol=1e-5)
    both = seam_inpaint(sampler, 120, block, block, 112, tempo=None)
    right = grid - math.floor(112 * grid / 120)
    assert both is not None and both[1][0, 0, -right:].tolist() == [1.0] * right
    assert both[1].sum() == known + right and torch.equal(both[0][..., :known], values[..., :known])
    assert seam_inpaint(sampler, 120, None, tempo=None) is None
