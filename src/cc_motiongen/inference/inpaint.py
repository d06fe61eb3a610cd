"""Inpainting on the draw grid: known frames of physical motion -> values and mask.

A phrase is drawn on the model's grid of ``G = SpeculativeSampler.draw_frames(frames, tempo)``
frames; what is held (the previous phrase's end and the next phrase's start at a song's seams,
everything outside an edited stretch) is given as normalised values ``(1, 25, G)`` and a mask
``(1, 1 or 25, G)`` on that grid, fixed at every DDIM step (inpainting by replacement).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from cc_motiongen.data.augment import resample_motion
from cc_motiongen.inference.draw import Inpaint, resample_motion_frames
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import MotionDim


def seam_inpaint(
    sampler: SpeculativeSampler,
    frames: int,
    left: np.ndarray | None,
    right: np.ndarray | None = None,
    right_at: int = 0,
    *,
    tempo: float | None,
) -> Inpaint | None:
    """Known values ``(1, 25, G)`` normalised and mask ``(1, 1, G)`` on the draw grid
    ``G = sampler.draw_frames(frames, tempo)`` of a segment of ``frames`` output frames: its first
    ``len(left)`` frames are ``left`` (physical ``(L, 25)``: the previous phrase's end) and its
    frames ``right_at : right_at + len(right)`` are ``right`` (``(R, 25)``: the next phrase's
    start). None when neither is given. A block of output frames ``a .. b - 1`` covers the grid
    frames ``floor(a G / frames)`` to ``ceil((b - 1) G / frames)``, so its first and last frames
    are both held (grid times outside the block take its end values)."""
    blocks = [(at, b) for at, b in ((0, left), (right_at, right)) if b is not None and len(b)]
    if not blocks:
        return None
    grid = sampler.draw_frames(frames, tempo)
    values = np.zeros((grid, MotionDim.CHANNELS), dtype=np.float32)
    mask = np.zeros((1, 1, grid), dtype=np.float32)
    for at, block in blocks:
        # every grid frame from the block's first frame to its last, both held exactly (a
        # shorter block left the previous phrase's last frames out of the seam)
        g0 = math.floor(at * grid / frames)
        g1 = min(grid, math.ceil((at + len(block) - 1) * grid / frames) + 1)
        times = np.arange(g0, g1) * (frames / grid) - at  # in the block's output frames
        if len(block) >= 2:
            known = resample_motion(block, 1.0, np.clip(times, 0, len(block) - 1))
        else:
            known = np.repeat(block[-1:], g1 - g0, axis=0)
        values[g0:g1] = sampler.normalizer.normalize_motion(known)
        mask[..., g0:g1] = 1.0
    return torch.as_tensor(values.T[None].copy()), torch.as_tensor(mask)


def edit_inpaint(
    sampler: SpeculativeSampler,
    window: np.ndarray,
    a: int,
    b: int,
    held: list[int],
    *,
    tempo: float | None,
) -> Inpaint:
    """Known values ``(1, 25, G)`` normalised and mask ``(1, 25, G)`` on the draw grid at
    ``tempo`` (:meth:`SpeculativeSampler.draw_frames`, as ``generate`` draws it): every
    channel outside output frames ``a:b`` of ``window (W, 25)``, the held channels inside."""
    frames = window.shape[0]
    grid = sampler.draw_frames(frames, tempo)
    on_grid = window if grid == frames else resample_motion_frames(window, grid)
    values = sampler.normalizer.normalize_motion(on_grid).astype(np.float32)
    times = np.arange(grid) * (frames / grid)  # in output frames
    outside = (times < a) | (times > b - 1)
    mask = np.zeros((1, MotionDim.CHANNELS, grid), dtype=np.float32)
    mask[..., outside] = 1.0
    mask[:, held, :] = 1.0
    return torch.as_tensor(values.T[None].copy()), torch.as_tensor(mask)
