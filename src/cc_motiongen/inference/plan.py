"""How many candidates a generation draws per round and in all.

Fixed mode draws ``sampling.num_candidates`` in rounds of at most ``sampling.max_batch``;
adaptive mode (``min_passing`` K, ``max_candidates`` M) keeps drawing rounds until K candidates
pass or M are drawn.
"""

from __future__ import annotations

from dataclasses import dataclass

from cc_motiongen.config import SamplingConfig
from cc_motiongen.errors import ConfigError


@dataclass(frozen=True)
class Plan:
    """How many candidates to draw per round and in all, and when to stop early."""

    round_size: int
    budget: int
    min_passing: int | None  # None: draw the whole budget


def plan(sampling: SamplingConfig) -> Plan:
    """The drawing plan of a sampling config (adaptive when min_passing or max_candidates)."""
    if sampling.min_passing is None and sampling.max_candidates is None:
        return Plan(min(sampling.max_batch, sampling.num_candidates), sampling.num_candidates, None)
    k = sampling.min_passing or 1
    m = sampling.max_candidates or max(sampling.num_candidates, k)
    if k > m:
        raise ConfigError(
            "adaptive sampling needs min_passing <= max_candidates",
            key="sampling.min_passing",
            expected=f"<= {m}",
            found=k,
        )
    return Plan(min(sampling.max_batch, sampling.num_candidates, m), m, k)
