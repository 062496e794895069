"""The ``pcm`` baseline: point-cloud maximisation (Algorithm 2 of the ConMax3D paper).

Each frame is the set of 3D points it sees; PCM greedily picks the frame that adds the most
points not yet seen, through the one coverage engine
(:func:`conmax3d.selectors.greedy.greedy_lazy`). ``Pick.gain`` is the number of new points,
``Pick.coverage`` the fraction of the points the pool sees that are covered after the pick.

Where the points come from (see :mod:`conmax3d.selectors.sfm`): the input's own complete
COLMAP model when it has one (``frames.colmap_dir``), else sparse SfM with pycolmap on the
frames, kept under ``ctx.cache.root / "sfm"`` (else ``ctx.workdir / "sfm"``, else a temporary
folder) and reused. PCM does not depend on ``ctx.seed``: SfM runs with a fixed seed.
``dense="auto"`` then replaces the sparse points by fused dense points when pycolmap was
built with CUDA (``"always"`` requires CUDA and also densifies inputs that carry a model, by
running SfM on the frames; ``"never"`` skips it). Dense reconstruction has not been run in
this project's CPU-only environment.

Frames SfM could not register see no points (``stats["unregistered"]`` lists them, with a
warning). When every remaining gain is 0 before ``k`` picks, the rest are filled with
evenly spaced frames (:func:`conmax3d.selectors.windows.evenly_spaced`) over the remaining
pool frames in input order, marked ``Pick.filled``. ``SelectionResult.curve`` is the covered
fraction after each greedy pick, run until nothing is left to gain.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.errors import InputError, check_choice, check_int
from conmax3d.registry import SELECTORS
from conmax3d.selectors.base import Pick, SelectContext, SelectionResult
from conmax3d.selectors.greedy import GreedyStep, greedy_lazy
from conmax3d.selectors.sfm import (
    SfMOptions,
    Visibility,
    dense_visibility,
    has_complete_model,
    read_model_visibility,
    run_sfm,
    sfm_visibility,
    sfm_workspace_key,
    workspace_for,
)
from conmax3d.selectors.windows import evenly_spaced
from conmax3d.sources.colmap_model import COLMAP_READ_ERRORS

#: A model that cannot be read makes pcm run SfM on the frames instead (with a warning).
MODEL_ERRORS: tuple[type[BaseException], ...] = (InputError, *COLMAP_READ_ERRORS)

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

_MAX_NAMES_IN_WARNING = 10


def pcm_picks(
    vis: Visibility, pool: list[int], k: int
) -> tuple[list[Pick], list[float], list[GreedyStep]]:
    """Greedy PCM over ``pool`` with the fill rule; also the full greedy curve.

    Args:
        vis: Points seen by each frame.
        pool: Candidate frames, sorted.
        k: Budget.

    Returns:
        The picks (at most ``min(k, len(pool))``), the covered fraction after each step of
        the greedy run to exhaustion, and those steps.
    """
    steps = greedy_lazy(vis.points, vis.n_points, len(pool), candidates=pool)
    reachable = steps[-1].total if steps else 0.0
    curve = [s.total / reachable for s in steps]
    m = min(k, len(pool))
    picks = [Pick(index=s.item, gain=s.gain, coverage=s.total / reachable) for s in steps[:m]]
    if len(picks) < m:
        taken = {p.index for p in picks}
        rest = [i for i in pool if i not in taken]
        last = picks[-1].coverage if picks else 0.0
        picks += [
            Pick(index=rest[j], gain=0.0, coverage=last, filled=True)
            for j in evenly_spaced(len(rest), m - len(picks))
        ]
    return picks, curve, steps


@SELECTORS.register("pcm")
@dataclass
class PCMSelector:
    """Greedy maximum of unique 3D points (see the module docstring).

    Args:
        dense: ``"auto"`` (dense points when pycolmap has CUDA), ``"never"`` or ``"always"``.
        use_model: Use the input's complete COLMAP model when it has one (else always SfM).
        max_side: Long side of the images SfM sees, in pixels.
        single_camera: SfM with one shared SIMPLE_RADIAL camera (video, LLFF captures).
        exhaustive_max: Exhaustive matching up to this many frames, sequential beyond.
    """

    dense: str = "auto"
    use_model: bool = True
    max_side: int = 504
    single_camera: bool = True
    exhaustive_max: int = 100
    name: str = "pcm"

    def __post_init__(self) -> None:
        check_choice("dense", self.dense, ("auto", "never", "always"))
        check_choice("use_model", self.use_model, (True, False))
        check_choice("single_camera", self.single_camera, (True, False))
        self.max_side = check_int("max_side", self.max_side, low=64)
        self.exhaustive_max = check_int("exhaustive_max", self.exhaustive_max, low=2)

    def params(self) -> dict[str, Any]:
        return {
            "dense": self.dense,
            "use_model": self.use_model,
            "max_side": self.max_side,
            "single_camera": self.single_camera,
            "exhaustive_max": self.exhaustive_max,
        }

    def visibility(
        self, frames: FrameSet, ctx: SelectContext
    ) -> tuple[Visibility, dict[str, float], list[str]]:
        """Points seen by each frame, with the seconds spent and any warnings."""
        import pycolmap

        timings: dict[str, float] = {}
        warnings: list[str] = []
        want_dense = self.dense == "always" or (self.dense == "auto" and pycolmap.has_cuda)
        if self.dense == "always" and not pycolmap.has_cuda:
            raise InputError(
                "pcm dense='always' needs pycolmap built with CUDA "
                "(patch-match stereo); use dense='auto' or 'never'"
            )
        model = frames.colmap_dir
        if model is not None and self.use_model and self.dense != "always":
            if not has_complete_model(model):
                log.info("%s is not a complete COLMAP model; running SfM on the frames", model)
                model = None
        else:
            model = None
        if model is not None:
            t0 = time.perf_counter()
            try:
                vis = read_model_visibility(model, frames)
            except MODEL_ERRORS as exc:  # a truncated, corrupt or foreign model
                warnings.append(
                    f"could not read the COLMAP model {model} ({exc}); "
                    "running SfM on the frames instead"
                )
            else:
                timings["read_model"] = time.perf_counter() - t0
                if vis.registered.any():
                    return vis, timings, warnings
                warnings.append(
                    f"the COLMAP model {model} names none of the frames; "
                    "running SfM on the frames instead"
                )
        opts = SfMOptions(
            max_side=self.max_side,
            single_camera=self.single_camera,
            exhaustive_max=self.exhaustive_max,
        )  # COLMAP's seed stays fixed (SfMOptions.seed): one reconstruction for every ctx.seed
        key = sfm_workspace_key(frames, opts)
        cache_root = None if ctx.cache is None else ctx.cache.root
        workspace, tmp = workspace_for(key, cache_root, ctx.workdir)
        try:
            t0 = time.perf_counter()
            info = run_sfm(frames, workspace, opts, ctx.progress)
            vis = sfm_visibility(workspace, len(frames))
            timings["sfm"] = time.perf_counter() - t0
            vis.info.update(
                cached=info["cached"],
                n_models=info["n_models"],
                model_sizes=info["model_sizes"],
                matcher=info["matcher"],
                workspace=None if tmp is not None else str(workspace),
            )
            if want_dense and vis.registered.any():
                t0 = time.perf_counter()
                names = {f"frame_{i:05d}.png": i for i in range(len(frames))}
                sparse_info = vis.info
                vis = dense_visibility(workspace, vis, names, workspace / "images")
                vis.info.update(sparse_info)
                timings["dense"] = time.perf_counter() - t0
        finally:
            if tmp is not None:
                tmp.cleanup()
        return vis, timings, warnings

    def select(self, frames: FrameSet, k: int, ctx: SelectContext) -> SelectionResult:
        """Pick ``min(k, len(pool))`` frames by greedy point coverage (then the fill rule)."""
        k = check_int("k", k, low=1)
        pool = ctx.pool_indices(len(frames))
        vis, timings, warnings = self.visibility(frames, ctx)
        t0 = time.perf_counter()
        picks, curve, steps = pcm_picks(vis, pool, k)
        timings["greedy"] = time.perf_counter() - t0
        unregistered = [frames.records[i].name for i in pool if not vis.registered[i]]
        if unregistered:
            shown = ", ".join(unregistered[:_MAX_NAMES_IN_WARNING])
            more = len(unregistered) - _MAX_NAMES_IN_WARNING
            warnings.append(
                f"{len(unregistered)} of {len(pool)} pool frames are not in the "
                f"{'COLMAP model' if vis.source == 'colmap' else 'SfM reconstruction'} and "
                f"see no 3D points: {shown}{f' and {more} more' if more > 0 else ''}"
            )
        n_filled = sum(p.filled for p in picks)
        if n_filled:
            warnings.append(
                f"pcm: no frame adds new 3D points after {len(picks) - n_filled} "
                f"picks; {n_filled} filled with evenly spaced frames"
            )
        # select() logs result.warnings once; logging them here too printed each twice.
        pool_points = int(steps[-1].total) if steps else 0
        stats: dict[str, Any] = {
            "source": vis.source,
            "n_points": vis.n_points,
            "pool_points": pool_points,
            "covered_points": int(sum(p.gain or 0 for p in picks)),
            "registered": int(vis.registered[pool].sum()) if pool else 0,
            "unregistered": unregistered,
            "filled": n_filled,
            "model_dir": None if vis.model_dir is None else str(vis.model_dir),
        }
        stats.update({k_: v for k_, v in vis.info.items() if k_ not in stats})
        return SelectionResult(
            unit="3D points",
            method=self.name,
            picks=picks,
            params={**self.params(), "seed": ctx.seed},
            stats=stats,
            timings=timings,
            curve=curve,
            warnings=warnings,
            artifacts={
                "curve_order": np.array([s.item for s in steps], dtype=np.int32),
                "curve": np.array(curve, dtype=np.float64),
                "points_per_frame": np.array([len(p) for p in vis.points], dtype=np.int32),
            },
        )
