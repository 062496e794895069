"""The benchmark harness: select frames, train a reconstruction, score held-out views.

:func:`run_bench` runs every (scene, method, k, seed, trainer seed) combination of a
:class:`BenchConfig` with one backend and writes one folder per run::

    RESULTS/<scene>/<method>/k<k>/s<seed>t<trainer_seed>_<backend>/
        config.json     the run (scene, method, k, seeds, backend params, scene info)
        selection.json  the selection (docs/selection-schema.md) plus "test_indices"
        metrics.json    PSNR / SSIM / LPIPS per test view and their mean (written last)
        timings.json    seconds: selection stages, scene, train, render, metrics
        renders/<name>.png   the test renders
        error.json      instead of metrics.json, when the selection or training failed

A run whose ``metrics.json`` exists and whose settings (``config.json["settings"]``) equal
the current ones is skipped unless ``overwrite``, so an interrupted benchmark resumes where
it stopped.

Protocols:
    * ``holdout`` (default, LLFF convention): the test views are every ``holdout_every``-th
      frame by sorted name (positions 0, 8, 16, ...), the same for every method; selectors
      pick from the remaining frames (``SelectContext.pool``).
    * ``complement`` (the ConMax3D paper's): selectors pick from all frames and the test
      views are all frames not selected.
    * ``holdout-phases``: the holdout grid at each offset of ``holdout_phases`` (at least
      4), one run per phase (folder suffix ``_p<offset>``), the same test views for every
      method within a phase; the summary reports the mean over phases and their spread.

Scenes without poses (a video, an image folder) are reconstructed once by SfM
(:mod:`conmax3d.bench.harness.sfm_scene`, cached by content); unregistered frames leave pool and
test set and are counted in ``config.json["scene_info"]["sfm"]``. A posed scene without
points (a nerfstudio transforms.json, LLFF without points3D.bin) gets points triangulated
with its own cameras (:mod:`conmax3d.bench.harness.posed_points`, cached by content, recorded
in ``scene_info["triangulation"]``; ``scene_info["points"]`` says "triangulated"). A scene
that cannot be opened or reconstructed gets an ``error.json`` (stage "scene") in each of its
runs, and the benchmark goes on. Stress variants (:mod:`conmax3d.bench.harness.variants`) run
as scene ``<scene>@<variant>``: the pool is stressed, the test views are the clean originals.

``seeds`` apply to the methods in ``seeded_methods`` (random); the other methods are
deterministic and run with the first seed only. ``trainer_seeds`` apply to every method,
so the spread between two trainings of the same selection is measured too.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import logging
import os
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.bench.harness.config import (  # noqa: F401  (re-exported: the harness's API)
    PROTOCOLS,
    SYNTHETIC_PREFIX,
    BenchConfig,
    RunSpec,
    holdout_split,
    plan_runs,
    resolve_scene,
    scene_name,
    selector_name,
)
from conmax3d.bench.splat.base import Backend, TrainContext
from conmax3d.errors import ConMax3DError, UsageError
from conmax3d.outputs.write import jsonable
from conmax3d.progress import ProgressCallback, no_progress

if TYPE_CHECKING:
    from conmax3d.bench.harness.scenes import BenchScene
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)


def _write_json(path: Path, data: Any) -> None:
    """Write atomically: a crash never leaves a half-written file under ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(jsonable(data), f, indent=2, allow_nan=True)
    os.replace(tmp, path)


def _save_png(path: Path, img: np.ndarray) -> None:
    from PIL import Image

    arr = (np.clip(np.asarray(img, dtype=np.float32), 0, 1) * 255 + 0.5).astype(np.uint8)
    Image.fromarray(arr).save(path)


def run_settings(config: BenchConfig, backend: Backend, method: str) -> dict[str, Any]:
    """What a finished run's results depend on besides its RunSpec (compared on resume)."""
    params = backend.params()
    settings = jsonable(
        {
            "protocol": config.protocol,
            "holdout_every": config.holdout_every if config.protocol != "complement" else None,
            "long_side": config.long_side,
            "select_long_side": config.select_long_side,
            "source_params": config.source_params,
            "iterations": params.get("iterations", config.iterations),
            "backend_params": params,
            "method_params": config.method_params.get(method, {}),
            "lpips": list(config.lpips),
            "points": config.points,
            "max_points": config.max_points,
        }
    )
    if config.protocol == "holdout" and config.holdout_offset:
        # Only when set, so that runs recorded before the option existed stay valid.
        settings["holdout_offset"] = config.holdout_offset
    if config.variants != ["clean"]:
        settings["variant_seed"] = config.variant_seed
    if config.sfm:
        settings["sfm"] = jsonable(config.sfm)
    if config.train_from != "memory":
        # Only when set, so that runs recorded before the option existed stay valid.
        settings["train_from"] = config.train_from
    settings["selector"] = selector_identity(method, config.method_params.get(method))
    return settings


def selector_identity(method: str, params: dict[str, Any] | None) -> dict[str, Any]:
    """The class and every resolved parameter of the selector a method entry runs.

    Part of a run's settings, so that a finished run is not taken for a run of another
    selector that now has its name, or of the same selector with other defaults.
    """
    from conmax3d.registry import SELECTORS

    selector = SELECTORS.create(selector_name(method), **(params or {}))
    cls = type(selector)
    is_instance = dataclasses.is_dataclass(selector) and not isinstance(selector, type)
    fields = dataclasses.asdict(selector) if is_instance else {}  # type: ignore[arg-type]
    return jsonable({"class": recorded_class(cls), "params": fields})


def recorded_class(cls: type) -> str:
    """How run settings name a selector class: its module and name, or its ``RECORDED_AS``
    when it has one (a class that moved or was renamed after runs were recorded keeps the
    name they hold). Only the class's own attribute counts: a subclass is another selector.
    """
    own = cls.__dict__.get("RECORDED_AS")
    return own if isinstance(own, str) else f"{cls.__module__}.{cls.__qualname__}"


def _class_recorded_as(name: str) -> Any:
    """The class that :func:`recorded_class` names ``name``: a registered selector's, else
    the class at that module path."""
    from conmax3d.registry import SELECTORS

    for registered in SELECTORS.names():
        factory = SELECTORS.get(registered)
        if isinstance(factory, type) and recorded_class(factory) == name:
            return factory
    module, _, qualname = name.rpartition(".")
    return getattr(importlib.import_module(module), qualname)


def _comparable(settings: Any) -> Any:
    """``settings`` as compared on resume: through JSON, so that tuples and lists, ints and
    floats agree, and with the pinned builds' folder reduced to whether one is named.

    Where the pins lie is not what a run depends on (the pin's key and the model's
    fingerprint, in the record's ``scene_info``, are), and the folder is absolute: without
    this, a run made from one checkout would be run again from another.
    """
    out = json.loads(json.dumps(settings))
    sfm = out.get("sfm") if isinstance(out, dict) else None
    if isinstance(sfm, dict) and "pins" in sfm:
        sfm["pins"] = bool(sfm["pins"])
    return out


def _without_new_defaults(settings: dict[str, Any], old: Any) -> dict[str, Any]:
    """``settings`` without the selector parameters that ``old`` does not record and that
    hold the value that keeps the selector as it was: a parameter added later does not make
    every recorded run of it run again.

    That value is the class's default, unless the class names another in its
    ``BEFORE_ADDED`` mapping (a parameter whose default changed the selector when it was
    added: a record without it was made with that value, not with the default)."""
    try:
        new_sel, old_sel = settings["selector"], old["selector"]
        if new_sel["class"] != old_sel["class"]:
            return settings
        cls = _class_recorded_as(new_sel["class"])
        defaults = {
            f.name: f.default
            for f in dataclasses.fields(cls)
            if f.default is not dataclasses.MISSING
        }
    except (KeyError, TypeError, AttributeError, ImportError, ValueError):
        return settings
    defaults.update(getattr(cls, "BEFORE_ADDED", {}))
    params = dict(new_sel["params"])
    for key in set(params) - set(old_sel["params"]):
        if key in defaults and json.dumps(jsonable(defaults[key])) == json.dumps(params[key]):
            del params[key]
    return {**settings, "selector": {**new_sel, "params": params}}


def _is_done(folder: Path, settings: dict[str, Any]) -> bool:
    """A run is done when its metrics.json exists and its settings equal ``settings``."""
    if not (folder / "metrics.json").is_file():
        return False
    try:
        old = json.loads((folder / "config.json").read_text()).get("settings")
    except (OSError, ValueError):
        return False
    if _comparable(old) != _comparable(_without_new_defaults(settings, old)):
        log.warning("%s: finished with other settings; running it again", folder)
        return False
    return True


def preflight(config: BenchConfig, backend: Backend, results_dir: Path) -> None:
    """Check every requirement of ``config`` before the first run: minutes of training must
    not end in a missing file.

    Checked: the LPIPS weights of ``config.lpips`` (present and with the expected hash),
    the backend's own requirements (its ``check()``: compiler, CUDA, packages), and that
    every scene exists and is a readable kind of input.

    Raises:
        ConMax3DError: One line listing every problem found.
    """
    from conmax3d.bench.metrics.lpips import load_weights
    from conmax3d.sources import detect_kind

    problems: list[str] = []
    for net in config.lpips:
        try:
            load_weights(net)
        except ConMax3DError as exc:
            problems.append(str(exc))
    check = getattr(backend, "check", None)
    if callable(check):
        problems += list(check())
    for scene in config.scenes:
        if scene.startswith(SYNTHETIC_PREFIX):
            continue  # generated into the results folder
        path = resolve_scene(scene, config.data_dir, results_dir)
        if not path.exists():
            where = "" if Path(scene).is_absolute() else " (set --data-dir or $CONMAX3D_DATA)"
            problems.append(f"scene {scene}: {path} does not exist{where}")
            continue
        try:
            detect_kind(path)
        except ConMax3DError as exc:
            problems.append(f"scene {scene}: {exc}")
    if problems:
        raise ConMax3DError("cannot start the benchmark: " + "; ".join(problems))


def run_bench(
    config: BenchConfig,
    results_dir: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    backend: Backend | None = None,
    executor: Any = None,
    resources: Any = None,
) -> list[Path]:
    """Run the benchmark and return the folders of every planned run, in plan order.

    Before the first run, :func:`preflight` checks the weights, backend and scenes.

    A run is skipped when its ``metrics.json`` exists and was made with the same settings
    (resolution, iterations, backend and selector parameters...; see :func:`run_settings`);
    a run made with other settings is run again. A run whose selection or training fails
    with a :class:`~conmax3d.errors.ConMax3DError` (bad input, SfM failure...) gets an
    ``error.json`` instead of ``metrics.json`` and the benchmark goes on; it is retried on
    the next call. Other exceptions are bugs and propagate.

    Args:
        config: What to run.
        results_dir: Output root (created).
        overwrite: Re-run every run, finished or not.
        progress: Callback; stage "bench" counts runs, inner stages are passed through.
        backend: An already built backend to use instead of creating ``config.backend``
            from the registry (its ``name`` must equal ``config.backend``).
        executor: Where the trainings run (:mod:`conmax3d.parallel`; default ``local``
            with one worker: one training after another, each using every core). With
            several workers (or ``ray``, where each training is a Ray task) the
            selections of a batch of runs (:data:`TRAIN_BATCH`, within one scene) are
            made first, in this process, and then their trainings share the workers; the
            records are the same.
        resources: What one training reserves on the executor (default: ``threads``
            CPUs, or 1, and no GPU).

    Returns:
        One folder per planned run; finished runs hold ``metrics.json``, failed ones
        ``error.json``.
    """
    from conmax3d.bench.harness import oracle  # noqa: F401  (registers the oracle references)
    from conmax3d.bench.harness.scenes import build_bench_scene
    from conmax3d.bench.harness.train_folder import build_from_folder
    from conmax3d.bench.splat.base import BACKENDS
    from conmax3d.outputs.selection import selection_document
    from conmax3d.pipeline.select import select
    from conmax3d.registry import SELECTORS

    cb = progress or no_progress
    root = Path(results_dir)
    root.mkdir(parents=True, exist_ok=True)
    _write_json(root / "bench.json", config.to_dict())
    for m in config.methods:
        SELECTORS.get(selector_name(m))  # fail before any work on an unknown name
    if backend is None:
        backend = BACKENDS.create(config.backend, **config.resolved_backend_params())
    elif backend.name != config.backend:
        raise UsageError(f"backend {backend.name!r} given for config.backend={config.backend!r}")
    runs = plan_runs(config)
    settings = {m: run_settings(config, backend, m) for m in config.methods}
    todo = [r for r in runs if overwrite or not _is_done(r.folder(root), settings[r.method])]
    if todo:
        preflight(config, backend, root)
    log.info("benchmark: %d runs, %d to do", len(runs), len(todo))
    done = 0
    cb("bench", 0, len(todo))
    from conmax3d.parallel import Resources, make_executor

    ex = make_executor(executor, **({} if executor else {"workers": 1}))
    res = resources or Resources(cpus=float(config.threads or 1))
    # Parallel workers train several selections together: the selections run first (in
    # this process), so that one trainer seed per cell still keeps every worker busy.
    # One batch: its selections (sent to each worker once) and its runs, each naming the
    # position of its selection.
    selections: list[_TrainShared] = []
    trainings: list[tuple[int, RunSpec]] = []

    def finished(_pos: int, _value: Any) -> None:
        nonlocal done
        done += 1
        cb("bench", done, len(todo))

    def train() -> None:
        if not trainings:
            return
        ex.map(
            _train_task,
            list(selections),
            list(trainings),
            on_result=finished,
            label=lambda item: f"run {item[1].folder(root)}",
            resources=res,
        )
        selections.clear()
        trainings.clear()

    for scene in config.scenes:
        base = scene_name(scene)
        pending = [r for r in todo if r.scene.split("@", 1)[0] == base]
        if not pending:
            continue
        try:
            frames, scene_extra = _open_scene(scene, config, root, cb)
        except ConMax3DError as exc:  # an undecodable video, an SfM that failed...
            for r in pending:
                _record_error(r.folder(root), "scene", exc)
            done += len(pending)
            cb("bench", done, len(todo))
            continue
        splits: dict[tuple[str, int | None], Any] = {}
        groups: dict[tuple[str, str, int, int, int | None], list[RunSpec]] = {}
        for r in pending:
            groups.setdefault((r.scene, r.method, r.k, r.seed, r.phase), []).append(r)
        for (run_scene, method, k, seed, phase), group in groups.items():
            variant = run_scene.partition("@")[2] or "clean"
            try:
                if (variant, phase) not in splits:
                    splits[(variant, phase)] = _split(frames, config, variant, phase, root, base)
                vframes, pool, test, variant_info = splits[(variant, phase)]
                sel = select(
                    vframes,
                    k,
                    method=selector_name(method),
                    params=config.method_params.get(method),
                    seed=seed,
                    pool=pool,
                    cache_dir=config.cache_dir,
                    progress=cb,
                )
                chosen = set(sel.indices)
                test_idx = (
                    test if test is not None else [i for i in range(len(frames)) if i not in chosen]
                )
                t0 = time.perf_counter()
                build = (
                    build_bench_scene
                    if config.train_from == "memory"
                    else partial(build_from_folder, work_dir=root)
                )
                bscene = build(
                    vframes,
                    sel.indices,
                    test_idx,
                    long_side=config.long_side,
                    points=config.points,
                    max_points=config.max_points,
                )
                t_scene = time.perf_counter() - t0
                bscene.info.update(scene_extra, **variant_info)
            except ConMax3DError as exc:
                for r in group:
                    _record_error(r.folder(root), "select", exc)
                done += len(group)
                cb("bench", done, len(todo))
                continue
            sel_doc = selection_document(sel)
            sel_doc["test_indices"] = list(test_idx)
            sel_doc["test_names"] = bscene.test_names
            selections.append(
                _TrainShared(
                    root,
                    config,
                    backend,
                    bscene,
                    sel_doc,
                    sel.timings,
                    t_scene,
                    settings[method],
                    # A callback cannot reach this process from another one.
                    progress=no_progress if ex.remote else cb,
                )
            )
            trainings.extend((len(selections) - 1, r) for r in group)
            # One process: train each selection before the next one. Workers: a batch at
            # a time, so that memory holds a few selections' images, not every one's.
            if not ex.remote or len(trainings) >= TRAIN_BATCH:
                train()
        train()
    return [r.folder(root) for r in runs]


def _open_scene(
    scene: str, config: BenchConfig, root: Path, cb: ProgressCallback
) -> tuple[FrameSet, dict[str, Any]]:
    """The scene's frames with cameras: the source's own, else from SfM (cached).

    A posed scene without points gets points triangulated with its own cameras (cached)
    unless ``config.points`` is "random"; ``scene_info["triangulation"]`` records it.
    """
    from conmax3d.bench.harness.posed_points import attach_points, model_points_file
    from conmax3d.bench.harness.sfm_scene import sfm_scene
    from conmax3d.cache import default_cache_dir
    from conmax3d.sources import open_source

    path = resolve_scene(scene, config.data_dir, root)
    frames = open_source(path, long_side=config.select_long_side, **config.source_params)
    cache = Path(config.cache_dir) if config.cache_dir else default_cache_dir()
    if frames.cameras is not None:
        if config.points == "random" or model_points_file(frames) is not None:
            return frames, {}
        posed, tri = attach_points(
            path,
            frames,
            config.triangulation_options(),
            cache,
            source_params=config.source_params,
            progress=cb,
        )
        return posed, {"triangulation": tri}
    posed, info = sfm_scene(
        path, frames, config.sfm_options(), cache, source_params=config.source_params, progress=cb
    )
    return posed, {"sfm": info}


def _split(
    frames: FrameSet,
    config: BenchConfig,
    variant: str,
    phase: int | None,
    root: Path,
    base: str,
) -> tuple[FrameSet, list[int] | None, list[int] | None, dict[str, Any]]:
    """``(frames, pool, test, info)`` of one variant and holdout phase of a scene."""
    if config.protocol == "complement":
        return frames, None, None, {}
    offset = config.holdout_offset if phase is None else phase
    pool, test = holdout_split(frames.names, config.holdout_every, offset)
    info: dict[str, Any] = {} if phase is None else {"holdout_phase": phase}
    if variant == "clean":
        return frames, pool, test, info
    from conmax3d.bench.harness.variants import stressed_frames

    folder = root / "_scenes" / f"{base}@{variant}_o{offset}"
    vframes, vpool, vtest, vinfo = stressed_frames(
        frames, pool, test, variant, config.variant_seed, folder
    )
    return vframes, vpool, vtest, {**info, **vinfo}


#: With parallel workers, trainings are started in batches of at least this many runs
#: (each holds its training and test images until it is trained).
TRAIN_BATCH = 8


@dataclasses.dataclass
class _TrainShared:
    """What every training of one selection needs (sent to each worker once)."""

    root: Path
    config: BenchConfig
    backend: Backend
    bscene: BenchScene
    sel_doc: dict[str, Any]
    sel_timings: dict[str, float]
    t_scene: float
    settings: dict[str, Any]
    progress: ProgressCallback = no_progress


def _train_task(selections: list[_TrainShared], item: tuple[int, RunSpec]) -> None:
    """One training and its records; a ConMax3DError becomes the run's error.json."""
    s, r = selections[item[0]], item[1]
    ctx = TrainContext(seed=r.trainer_seed, progress=s.progress, threads=s.config.threads)
    try:
        _run_one(
            r,
            s.root,
            s.config,
            s.backend,
            s.bscene,
            s.sel_doc,
            s.sel_timings,
            s.t_scene,
            ctx,
            s.settings,
        )
    except ConMax3DError as exc:
        _record_error(r.folder(s.root), "train", exc)


def _record_error(folder: Path, stage: str, exc: Exception) -> None:
    log.error("%s: %s failed: %s", folder, stage, exc)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").unlink(missing_ok=True)
    _write_json(
        folder / "error.json", {"stage": stage, "type": type(exc).__name__, "message": str(exc)}
    )


def _run_one(
    run: RunSpec,
    root: Path,
    config: BenchConfig,
    backend: Backend,
    bscene: BenchScene,
    sel_doc: dict[str, Any],
    sel_timings: dict[str, float],
    t_scene: float,
    ctx: TrainContext,
    settings: dict[str, Any],
) -> None:
    from conmax3d.bench.metrics.image import evaluate

    out = run.folder(root)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").unlink(missing_ok=True)
    (out / "error.json").unlink(missing_ok=True)
    log.info("run %s", out.relative_to(root))
    t0 = time.perf_counter()
    rec = backend.fit_render(bscene.recon, ctx)
    t_fit = time.perf_counter() - t0
    renders = np.asarray(rec.renders, dtype=np.float32)
    expected = bscene.test_images.shape
    if renders.shape != expected:
        raise RuntimeError(
            f"backend {run.backend!r} returned renders of shape "
            f"{renders.shape}, expected {expected}"
        )
    t0 = time.perf_counter()
    metrics = evaluate(
        renders, bscene.test_images, lpips_nets=config.lpips, names=bscene.test_names
    )
    t_metrics = time.perf_counter() - t0
    for row, idx in zip(metrics["per_view"], bscene.test_indices, strict=True):
        row["index"] = idx
    if config.save_renders:
        rdir = out / "renders"
        rdir.mkdir(exist_ok=True)
        for name, img in zip(bscene.test_names, renders, strict=True):
            _save_png(rdir / f"{Path(name).stem}.png", img)
    run_cfg = {
        **dataclasses.asdict(run),
        **settings,
        "settings": settings,
        "scene_info": bscene.info,
        "n_train": len(bscene.train_indices),
        "n_test": len(bscene.test_indices),
    }
    _write_json(out / "config.json", run_cfg)
    _write_json(out / "selection.json", sel_doc)
    timings = {
        "select": dict(sel_timings),
        "scene": t_scene,
        "fit_render": t_fit,
        **{f"backend_{k}": v for k, v in rec.timings.items()},
        "metrics": t_metrics,
    }
    _write_json(out / "timings.json", timings)
    metrics["stats"] = dict(rec.stats)
    metrics["run"] = dataclasses.asdict(run)
    _write_json(out / "metrics.json", metrics)
