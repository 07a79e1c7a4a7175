"""The run's health: a disparity saturated at either end has no gradient left (the network
has collapsed and cannot recover), and ``COLLAPSE_STEPS`` such steps in a row stop the run."""

from __future__ import annotations

import sys

import torch

from simdepth.errors import SimdepthError

SATURATED_DISP = 1e-4
"""A sigmoid disparity whose maximum over a batch is below this has collapsed to max depth;
one whose minimum is above ``1 - SATURATED_DISP`` has collapsed to min depth."""
COLLAPSE_STEPS = 20
"""Consecutive saturated steps after which training stops (it cannot recover)."""


class TrainingCollapsed(SimdepthError, RuntimeError):
    """The disparity saturated at 0 or at 1 everywhere; the run cannot recover."""


def saturated_end(disp: torch.Tensor) -> str | None:
    """Which end a batch's sigmoid disparity ``disp`` (values in [0, 1]) sits at everywhere:
    ``"max-depth"`` (all below SATURATED_DISP), ``"min-depth"`` (all above 1 - SATURATED_DISP)
    or None. Either way the sigmoid's gradient is gone and the depth is one constant."""
    if float(disp.max()) < SATURATED_DISP:
        return "max-depth"
    if float(disp.min()) > 1.0 - SATURATED_DISP:
        return "min-depth"
    return None


class CollapseWatch:
    """Counts the steps in a row whose disparity is saturated (:func:`saturated_end`): a
    disparity at 0 or 1 everywhere (depth = max or min depth) has no gradient left, so such a
    run never recovers and is stopped instead of burning the budget."""

    def __init__(self, verbose: bool = True) -> None:
        self.verbose = verbose
        """print what happened and the remedies (on rank 0) before raising"""
        self.dead_steps = 0
        """consecutive steps with a saturated (collapsed) disparity"""

    def check(self, disp: torch.Tensor, step: int) -> None:
        """Count the step that has just made ``step`` steps and predicted ``disp``; raise
        :class:`TrainingCollapsed` at the ``COLLAPSE_STEPS``-th saturated step in a row."""
        end = saturated_end(disp)
        self.dead_steps = self.dead_steps + 1 if end else 0
        if self.dead_steps < COLLAPSE_STEPS:
            return
        value = 0 if end == "max-depth" else 1
        since = step - self.dead_steps + 1
        if self.verbose:
            print(
                f"\ntraining collapsed: the disparity has been saturated at {value} (depth = "
                f"--{end} everywhere) for {self.dead_steps} steps, since step {since}; it "
                "cannot recover. Start again with another --seed, a lower --lr, --clip-grad 1, "
                "or --pretrained ImageNet weights.",
                file=sys.stderr,
            )
        raise TrainingCollapsed(
            f"disparity saturated at {value} (depth = --{end}) since step {since}"
        )
