"""The level schedule of the multi-launch kernels: which kernel runs on which level, in which order,
reading which buffer. Pure Python (no Warp), so it is tested on its own.

One schedule serves the plain transform (:class:`~warpwave.warp_bridge.wavelets.WarpWavelets`:
:func:`analysis`, :func:`synthesis`) and the retarget
(:class:`~warpwave.warp_bridge.retarget.WarpRetargetPipeline`: :func:`retarget`, the same two with
``retarget=True``). The retarget differs in four places, all here: the finest analysis level
subtracts the source neutral; level 0's analysis update, the coarse map and level 0's synthesis
update are one launch (``analysis_update_map_synthesis``); synthesis reads the coefficients from the
work buffer (the whole retarget runs in place there); the finest synthesis level adds the target
neutral (update) and the target residual (prediction).

Buffers: ``"input"`` is the array a call reads, ``"work"`` the one it writes (they may be the same
array). Analysis runs finest to coarsest and synthesis coarsest to finest: level j + 1's details are
computed from level j's old vertices and level j's old vertices are updated from them, so each stage
needs the previous stage's writes.

An update launch is skipped on a lazy level (no update weights) unless it must run anyway: it reads
the input (moves the old vertices into the work buffer) or adds the target neutral.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

INPUT, WORK = "input", "work"
KERNELS = ("analysis_predict", "analysis_update", "analysis_update_map_synthesis", "synthesis_update",
           "synthesis_predict")


@dataclass(frozen=True)
class Step:
    """One launch. ``kernel``: a name in :data:`KERNELS` (:mod:`warpwave.kernels.lifting`); ``level``:
    j; ``source``: where the values the stage updates are read (``"input"`` or ``"work"``);
    ``coefficients``: where synthesis reads the detail coefficients; ``neutral``: subtract the source
    neutral (``has_neutral``); ``target``: add the target neutral (updates, ``add_target``) or the
    target residual (prediction, ``add_residual``)."""
    kernel: str
    level: int
    source: str = WORK
    coefficients: str = WORK
    neutral: bool = False
    target: bool = False

    @property
    def over_new_vertices(self) -> bool:
        """True: one thread per new vertex of the level (n_j, predictions); False: per old vertex (V_j)."""
        return self.kernel.endswith("predict")


def analysis(lazy: Sequence[bool], retarget: bool = False) -> tuple[Step, ...]:
    """Levels n-1 .. 0: prediction then update. ``lazy[j]``: level j has no update weights."""
    n = len(lazy)
    steps = []
    for j in range(n - 1, -1, -1):
        source = INPUT if j == n - 1 else WORK           # the finest level reads the input
        neutral = retarget and source == INPUT
        steps.append(Step("analysis_predict", j, source, neutral=neutral))
        if retarget and j == 0:
            # runs on a lazy level 0 too: it also applies the coarse maps
            steps.append(Step("analysis_update_map_synthesis", 0, source, neutral=neutral, target=n == 1))
        elif source == INPUT or not lazy[j]:
            steps.append(Step("analysis_update", j, source, neutral=neutral))
    return tuple(steps)


def synthesis(lazy: Sequence[bool], retarget: bool = False) -> tuple[Step, ...]:
    """Levels 0 .. n-1: update then prediction. Plain: the coefficients are the input; retarget: they
    are in the work buffer already (after :func:`analysis` and the level-0 step, which did level 0's
    update)."""
    n = len(lazy)
    coefficients = WORK if retarget else INPUT
    steps = []
    for j in range(n):
        source = INPUT if (j == 0 and not retarget) else WORK   # plain: level 0 reads the coarse input
        target = retarget and j == n - 1
        folded = retarget and j == 0
        if not folded and (source == INPUT or target or not lazy[j]):
            steps.append(Step("synthesis_update", j, source, coefficients, target=target))
        steps.append(Step("synthesis_predict", j, WORK, coefficients, target=target))
    return tuple(steps)


def retarget(lazy: Sequence[bool]) -> tuple[Step, ...]:
    """The whole multi-launch retarget: ``analysis(retarget=True) + synthesis(retarget=True)``;
    2n + 2n - 1 launches for n levels, fewer on lazy levels."""
    return analysis(lazy, retarget=True) + synthesis(lazy, retarget=True)
