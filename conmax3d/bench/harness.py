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

``seeds`` apply to the methods in ``seeded_methods`` (random); the other methods are
deterministic and run with the first seed only. ``trainer_seeds`` apply to every method,
so the spread between two trainings of the same selection is measured too.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.bench.base import Backend, TrainContext
from conmax3d.errors import ConMax3DError, InputError, UsageError, check_choice, check_int
from conmax3d.progress import ProgressCallback, no_progress

if TYPE_CHECKING:
    from conmax3d.bench.scenes import BenchScene

log = logging.getLogger(__name__)

PROTOCOLS = ("holdout", "complement")
#: Scene entries ``synthetic:<name>`` are generated (see :func:`resolve_scene`).
SYNTHETIC_PREFIX = "synthetic:"


@dataclass
class BenchConfig:
    """What to benchmark.

    Attributes:
        scenes: Scene folders (anything ``conmax3d.sources.open_source`` opens and that has
            cameras); relative paths are resolved against ``data_dir``. The results folder
            of a scene is its last path component.
        methods: Registered selector names.
        ks: Frame budgets.
        scene_ks: Per-scene budgets replacing ``ks`` (key: scene folder name).
        seeds: Selection seeds of the methods in ``seeded_methods``.
        seeded_methods: Methods whose selection depends on the seed.
        trainer_seeds: Backend seeds, for every method.
        backend: Registered backend name ("splat-cpu", "gsplat").
        backend_params: The backend's keyword parameters.
        iterations: Training iterations, passed to the backend as ``iterations`` unless
            ``backend_params`` sets it (None: the backend's default).
        method_params: Per-method selector parameters.
        protocol: "holdout" or "complement".
        holdout_every: Test-view spacing of the holdout protocol.
        long_side: Training / evaluation resolution (long side, pixels).
        select_long_side: Working resolution the selectors see.
        source_params: Extra keyword arguments of ``open_source`` (``downscale``...).
        data_dir: Folder relative scene paths are resolved against (None:
            ``$CONMAX3D_DATA``, else the current directory).
        lpips: LPIPS networks to report ("alex", "vgg").
        points: Point initialisation ("auto", "colmap", "random"; see bench.scenes).
        max_points: Cap on the initial points (seeded subset), None: all.
        threads: CPU threads for the backend (None: torch's default).
        cache_dir: Selector cache (None: the default cache folder).
        save_renders: Write the test renders as PNG.
    """

    scenes: list[str]
    methods: list[str]
    ks: list[int] = field(default_factory=lambda: [10])
    scene_ks: dict[str, list[int]] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    seeded_methods: list[str] = field(default_factory=lambda: ["random"])
    trainer_seeds: list[int] = field(default_factory=lambda: [0])
    backend: str = "splat-cpu"
    backend_params: dict[str, Any] = field(default_factory=dict)
    iterations: int | None = None
    method_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    protocol: str = "holdout"
    holdout_every: int = 8
    long_side: int = 126
    select_long_side: int = 504
    source_params: dict[str, Any] = field(default_factory=dict)
    data_dir: str | None = None
    lpips: list[str] = field(default_factory=lambda: ["alex", "vgg"])
    points: str = "auto"
    max_points: int | None = None
    threads: int | None = None
    cache_dir: str | None = None
    save_renders: bool = True

    def __post_init__(self) -> None:
        # A single value where a list is expected ("ks = 10") means a list of one.
        for name in (
            "scenes",
            "methods",
            "ks",
            "seeds",
            "trainer_seeds",
            "lpips",
            "seeded_methods",
        ):
            value = getattr(self, name)
            if isinstance(value, str | int):
                setattr(self, name, [value])
            else:
                setattr(self, name, list(value))
        if not self.scenes:
            raise UsageError("the benchmark config lists no scenes")
        if not self.methods:
            raise UsageError("the benchmark config lists no methods")
        for name, seq in (
            ("ks", self.ks),
            ("seeds", self.seeds),
            ("trainer_seeds", self.trainer_seeds),
        ):
            if not seq:
                raise UsageError(f"the benchmark config has an empty {name}")
        self.ks = [check_int("k", k, low=1) for k in self.ks]
        self.scene_ks = {
            s: [check_int("k", k, low=1) for k in ks] for s, ks in self.scene_ks.items()
        }
        self.seeds = [check_int("seed", s, low=0) for s in self.seeds]
        self.trainer_seeds = [check_int("trainer_seed", s, low=0) for s in self.trainer_seeds]
        check_choice("protocol", self.protocol, PROTOCOLS)
        check_int("holdout_every", self.holdout_every, low=2)
        check_int("long_side", self.long_side, low=16)
        check_int("select_long_side", self.select_long_side, low=16)
        if self.iterations is not None:
            check_int("iterations", self.iterations, low=1)
        names = [scene_name(s) for s in self.scenes]
        if len(set(names)) != len(names):
            raise UsageError(f"scene folder names must be unique, got {names}")
        unknown = set(self.scene_ks) - set(names)
        if unknown:
            raise UsageError(f"scene_ks names unknown scenes: {', '.join(sorted(unknown))}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchConfig:
        """Build from a parsed config file; unknown keys are an error."""
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(data) - known
        if extra:
            raise UsageError(f"unknown benchmark config keys: {', '.join(sorted(extra))}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> BenchConfig:
        """Read a ``.toml``, ``.yaml``/``.yml`` or ``.json`` config file."""
        p = Path(path)
        if not p.is_file():
            raise InputError(f"{p}: no such benchmark config")
        text = p.read_text()
        suffix = p.suffix.lower()
        try:
            if suffix == ".toml":
                try:
                    import tomllib
                except ImportError:  # Python 3.10
                    import tomli as tomllib  # type: ignore[no-redef]
                data = tomllib.loads(text)
            elif suffix in (".yaml", ".yml"):
                import yaml

                data = yaml.safe_load(text) or {}
            elif suffix == ".json":
                data = json.loads(text)
            else:
                raise UsageError(f"{p}: benchmark configs are .toml, .yaml or .json")
        except (ValueError, ImportError) as exc:  # tomllib/yaml/json parse errors
            if isinstance(exc, UsageError):
                raise
            raise InputError(f"{p}: cannot parse the benchmark config: {exc}") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def ks_for(self, scene: str) -> list[int]:
        """The budgets of ``scene`` (a scene entry or its folder name)."""
        return self.scene_ks.get(scene_name(scene), self.ks)

    def seeds_for(self, method: str) -> list[int]:
        return self.seeds if method in self.seeded_methods else self.seeds[:1]

    def resolved_backend_params(self) -> dict[str, Any]:
        params = dict(self.backend_params)
        if self.iterations is not None:
            params.setdefault("iterations", self.iterations)
        return params


@dataclass(frozen=True)
class RunSpec:
    """One benchmark run."""

    scene: str
    method: str
    k: int
    seed: int
    trainer_seed: int
    backend: str

    def folder(self, results_dir: Path) -> Path:
        return (
            results_dir
            / self.scene
            / self.method
            / f"k{self.k}"
            / f"s{self.seed}t{self.trainer_seed}_{self.backend}"
        )


def scene_name(scene: str) -> str:
    """The results-folder name of a scene entry (its last path component)."""
    if scene.startswith(SYNTHETIC_PREFIX):
        return scene[len(SYNTHETIC_PREFIX) :]
    return Path(scene.rstrip("/\\")).name


def resolve_scene(scene: str, data_dir: str | None, results_dir: Path | None = None) -> Path:
    """Path of a scene entry.

    ``synthetic:<name>`` is the synthetic scene of
    :func:`conmax3d.sources.synthetic.make_synthetic_scene`, written once into
    ``<results_dir>/_scenes/<name>``.
    """
    if scene.startswith(SYNTHETIC_PREFIX):
        if results_dir is None:
            raise UsageError(f"{scene}: a synthetic scene needs a results folder")
        try:
            from conmax3d.sources.synthetic import make_synthetic_scene
        except ImportError:
            raise InputError(f"{scene}: the synthetic scene generator is not available") from None
        folder = results_dir / "_scenes" / scene_name(scene)
        if not (folder / "transforms.json").is_file():
            folder.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tmp-"))
            make_synthetic_scene(tmp)
            shutil.rmtree(folder, ignore_errors=True)
            os.replace(tmp, folder)
        return folder
    p = Path(scene).expanduser()
    if p.is_absolute():
        return p
    base = data_dir if data_dir is not None else os.environ.get("CONMAX3D_DATA")
    return (Path(base).expanduser() / p) if base else p.resolve()


def plan_runs(config: BenchConfig) -> list[RunSpec]:
    """Every run of ``config``, grouped by scene, method, k and seed."""
    runs = []
    for scene in config.scenes:
        for method in config.methods:
            for k in config.ks_for(scene):
                for seed in config.seeds_for(method):
                    for ts in config.trainer_seeds:
                        runs.append(RunSpec(scene_name(scene), method, k, seed, ts, config.backend))
    return runs


def holdout_split(names: Sequence[str], every: int) -> tuple[list[int], list[int]]:
    """``(pool, test)`` indices: every ``every``-th frame by sorted name is a test view."""
    order = sorted(range(len(names)), key=lambda i: names[i])
    test = sorted(order[::every])
    tset = set(test)
    return [i for i in range(len(names)) if i not in tset], test


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    return x


def _write_json(path: Path, data: Any) -> None:
    """Write atomically: a crash never leaves a half-written file under ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(_jsonable(data), f, indent=2, allow_nan=True)
    os.replace(tmp, path)


def _save_png(path: Path, img: np.ndarray) -> None:
    from PIL import Image

    arr = (np.clip(np.asarray(img, dtype=np.float32), 0, 1) * 255 + 0.5).astype(np.uint8)
    Image.fromarray(arr).save(path)


def run_settings(config: BenchConfig, backend: Backend, method: str) -> dict[str, Any]:
    """What a finished run's results depend on besides its RunSpec (compared on resume)."""
    params = backend.params()
    return _jsonable(
        {
            "protocol": config.protocol,
            "holdout_every": config.holdout_every if config.protocol == "holdout" else None,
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


def _is_done(folder: Path, settings: dict[str, Any]) -> bool:
    """A run is done when its metrics.json exists and its settings equal ``settings``."""
    if not (folder / "metrics.json").is_file():
        return False
    try:
        old = json.loads((folder / "config.json").read_text()).get("settings")
    except (OSError, ValueError):
        return False
    # Compare through JSON so that tuples and lists, ints and floats agree.
    if json.loads(json.dumps(old)) != json.loads(json.dumps(settings)):
        log.warning("%s: finished with other settings; running it again", folder)
        return False
    return True


def run_bench(
    config: BenchConfig,
    results_dir: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    backend: Backend | None = None,
) -> list[Path]:
    """Run the benchmark and return the folders of every planned run, in plan order.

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

    Returns:
        One folder per planned run; finished runs hold ``metrics.json``, failed ones
        ``error.json``.
    """
    from conmax3d.bench.scenes import build_bench_scene
    from conmax3d.pipeline.outputs import selection_document
    from conmax3d.pipeline.select import select
    from conmax3d.registry import BACKENDS, SELECTORS
    from conmax3d.sources import open_source

    cb = progress or no_progress
    root = Path(results_dir)
    root.mkdir(parents=True, exist_ok=True)
    _write_json(root / "bench.json", config.to_dict())
    for m in config.methods:
        SELECTORS.get(m)  # fail before any work on an unknown name
    if backend is None:
        backend = BACKENDS.create(config.backend, **config.resolved_backend_params())
    elif backend.name != config.backend:
        raise UsageError(f"backend {backend.name!r} given for config.backend={config.backend!r}")
    runs = plan_runs(config)
    settings = {m: run_settings(config, backend, m) for m in config.methods}
    todo = [r for r in runs if overwrite or not _is_done(r.folder(root), settings[r.method])]
    log.info("benchmark: %d runs, %d to do", len(runs), len(todo))
    done = 0
    cb("bench", 0, len(todo))
    for scene in config.scenes:
        pending = [r for r in todo if r.scene == scene_name(scene)]
        if not pending:
            continue
        path = resolve_scene(scene, config.data_dir, root)
        frames = open_source(path, long_side=config.select_long_side, **config.source_params)
        if frames.cameras is None:
            raise InputError(f"{path}: the scene has no camera poses; cannot benchmark")
        pool, test = (
            holdout_split(frames.names, config.holdout_every)
            if config.protocol == "holdout"
            else (None, None)
        )
        groups: dict[tuple[str, int, int], list[RunSpec]] = {}
        for r in pending:
            groups.setdefault((r.method, r.k, r.seed), []).append(r)
        for (method, k, seed), group in groups.items():
            try:
                sel = select(
                    frames,
                    k,
                    method=method,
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
                bscene = build_bench_scene(
                    frames,
                    sel.indices,
                    test_idx,
                    long_side=config.long_side,
                    points=config.points,
                    max_points=config.max_points,
                )
                t_scene = time.perf_counter() - t0
            except ConMax3DError as exc:
                for r in group:
                    _record_error(r.folder(root), "select", exc)
                done += len(group)
                cb("bench", done, len(todo))
                continue
            sel_doc = selection_document(sel)
            sel_doc["test_indices"] = list(test_idx)
            sel_doc["test_names"] = bscene.test_names
            for r in group:
                ctx = TrainContext(seed=r.trainer_seed, progress=cb, threads=config.threads)
                try:
                    _run_one(
                        r,
                        root,
                        config,
                        backend,
                        bscene,
                        sel_doc,
                        sel.timings,
                        t_scene,
                        ctx,
                        settings[method],
                    )
                except ConMax3DError as exc:
                    _record_error(r.folder(root), "train", exc)
                done += 1
                cb("bench", done, len(todo))
    return [r.folder(root) for r in runs]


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
    from conmax3d.bench.metrics import evaluate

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
