"""Would the picks register? Sparse SfM on the chosen frames, and a repair that bridges gaps.

The most common complaint after a selection is that COLMAP registers only some of the
chosen frames: with k frames spread over a long capture, neighbouring picks may share too
few features to be matched. :func:`check_registration` runs the project's pycolmap SfM
(:func:`conmax3d.selectors.sfm.run_sfm`) on the picks alone and says which of them are in
the largest model.

:func:`ensure_registrable` repairs a selection in rounds, each one SfM run: every pick
outside the largest model is bridged towards its nearest registered pick (in input order,
which for a video or a capture folder is capture order) by the frame halfway between them,
added while the budget ``k + margin`` allows and swapped in for the stray pick otherwise.
It stops when every pick registers in one model, when nothing is left to bridge, or after
``rounds`` rounds, and returns the history so the user sees what changed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.selectors.sfm import SfMOptions, run_sfm, sfm_visibility, sfm_workspace_key

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)


@dataclass
class RegistrationCheck:
    """SfM on a set of picks.

    Attributes:
        picks: Frame indices checked, in the order given.
        registered: Whether each pick is in the largest model.
        model_sizes: Registered images of every model COLMAP made, largest first.
        seconds: SfM time (0 when the workspace was reused).
    """

    picks: list[int]
    registered: list[bool]
    model_sizes: list[int] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def fraction(self) -> float:
        """Fraction of the picks in the largest model."""
        return float(np.mean(self.registered)) if self.registered else 0.0

    @property
    def unregistered(self) -> list[int]:
        return [i for i, ok in zip(self.picks, self.registered, strict=True) if not ok]

    def to_dict(self, names: list[str]) -> dict[str, Any]:
        return {
            "picks": [names[i] for i in self.picks],
            "registered_fraction": self.fraction,
            "unregistered": [names[i] for i in self.unregistered],
            "model_sizes": self.model_sizes,
            "seconds": self.seconds,
        }


def check_registration(
    frames: FrameSet,
    picks: list[int],
    workdir: Path,
    opts: SfMOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> RegistrationCheck:
    """Run sparse SfM on ``picks`` alone (workspace under ``workdir``, reused by content)."""
    opts = opts or SfMOptions(single_camera=frames.kind in ("video", "llff"))
    sub = frames.subset(picks)
    workspace = Path(workdir) / sfm_workspace_key(sub, opts)
    info = run_sfm(sub, workspace, opts, progress)
    vis = sfm_visibility(workspace, len(sub))
    return RegistrationCheck(
        picks=list(picks),
        registered=[bool(r) for r in vis.registered],
        model_sizes=list(info.get("model_sizes", [])),
        seconds=0.0 if info.get("cached") else float(info.get("seconds", 0.0)),
    )


def bridge_frames(picks: list[int], registered: list[bool], pool: list[int]) -> dict[int, int]:
    """For each unregistered pick, the pool frame halfway to its nearest registered pick.

    Nearest is by position in ``pool`` (input order). Returns ``{stray pick: bridge frame}``
    for the strays that have a frame strictly between them and a registered pick; with no
    registered pick at all, the bridges go towards the pick nearest the middle of the picks.
    """
    pos = {f: p for p, f in enumerate(pool)}
    good = [pos[i] for i, ok in zip(picks, registered, strict=True) if ok]
    if not good:
        mid = sorted(pos[i] for i in picks)[len(picks) // 2]
        good = [mid]
    taken = {pos[i] for i in picks}
    out: dict[int, int] = {}
    for i, ok in zip(picks, registered, strict=True):
        if ok:
            continue
        p = pos[i]
        q = min(good, key=lambda g: (abs(g - p), g))
        b = (p + q) // 2
        if b not in taken and b != p:
            out[i] = pool[b]
            taken.add(b)
    return out


@dataclass
class Repair:
    """What :func:`ensure_registrable` did.

    Attributes:
        picks: The final picks (original ones kept in their order, added ones after).
        rounds: The check of each round (the first is the original selection's).
        added: Frames added; swapped: ``(removed, added)`` pairs.
        budget: ``k + margin``, the most picks allowed.
    """

    picks: list[int]
    rounds: list[RegistrationCheck]
    added: list[int]
    swapped: list[tuple[int, int]]
    budget: int

    @property
    def final(self) -> RegistrationCheck:
        return self.rounds[-1]


def ensure_registrable(
    frames: FrameSet,
    picks: list[int],
    pool: list[int],
    workdir: Path,
    *,
    margin: int,
    rounds: int = 3,
    opts: SfMOptions | None = None,
    progress: ProgressCallback = no_progress,
) -> Repair:
    """Bridge the picks that do not register, within ``len(picks) + margin`` frames.

    Args:
        frames: The frame set.
        picks: The selection, in pick order.
        pool: Candidate frame indices, in input order.
        workdir: Where SfM workspaces go.
        margin: Frames that may be added beyond ``len(picks)``; past it, strays are swapped.
        rounds: At most this many repairs (each a further SfM run).
        opts: SfM options.
        progress: Progress callback.
    """
    budget = len(picks) + margin
    current = list(picks)
    added: list[int] = []
    swapped: list[tuple[int, int]] = []
    history = [check_registration(frames, current, workdir, opts, progress)]
    for _ in range(rounds):
        last = history[-1]
        if all(last.registered):
            break
        bridges = bridge_frames(current, last.registered, sorted(pool))
        if not bridges:
            break
        for stray, bridge in bridges.items():
            if len(current) < budget:
                current.append(bridge)
                added.append(bridge)
            else:
                current[current.index(stray)] = bridge
                swapped.append((stray, bridge))
        history.append(check_registration(frames, current, workdir, opts, progress))
        log.info(
            "registration: round %d, %d of %d picks registered",
            len(history) - 1,
            sum(history[-1].registered),
            len(current),
        )
    return Repair(current, history, added, swapped, budget)
