"""Benchmark configuration: what to run, and how scenes and test views are chosen.

A :class:`BenchConfig` is read from a TOML, YAML or JSON file (:meth:`BenchConfig.load`);
:func:`plan_runs` expands it into one :class:`RunSpec` per (scene, method, k, seed,
trainer seed). The runner is :func:`conmax3d.bench.harness.run.run_bench`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from conmax3d.errors import InputError, UsageError, check_choice, check_int

if TYPE_CHECKING:
    from conmax3d.bench.harness.posed_points import TriangulationOptions
    from conmax3d.bench.harness.sfm_scene import SfMSceneOptions

PROTOCOLS = ("holdout", "complement", "holdout-phases")
#: Capture stress variants (conmax3d.bench.harness.stress); runs go to ``<scene>@<variant>``.
VARIANTS = ("clean", "pause", "blur", "exposure")
#: Scene entries ``synthetic:<name>`` are generated (see :func:`resolve_scene`).
SYNTHETIC_PREFIX = "synthetic:"


#: Where the trainer's frames come from (see ``BenchConfig.train_from``).
TRAIN_FROM = ("folder", "memory")


@dataclass
class BenchConfig:
    """What to benchmark.

    Attributes:
        scenes: Scene folders (anything ``conmax3d.sources.open_source`` opens and that has
            cameras); relative paths are resolved against ``data_dir``. The results folder
            of a scene is its last path component.
        methods: Registered selector names, or variants ``name@label`` (a selector with
            its own ``method_params`` entry and results folder, e.g. ``conmax3d@strata``).
        ks: Frame budgets.
        scene_ks: Per-scene budgets replacing ``ks`` (key: scene folder name).
        seeds: Selection seeds of the methods in ``seeded_methods``.
        seeded_methods: Methods whose selection depends on the seed.
        trainer_seeds: Backend seeds, for every method.
        backend: Registered backend name ("splat-cpu", "gsplat").
        backend_params: The backend's keyword parameters.
        iterations: Training iterations, passed to the backend as ``iterations`` unless
            ``backend_params`` sets it (None: the backend's default).
        method_params: Per-method (or per-variant) selector parameters.
        protocol: "holdout", "complement" or "holdout-phases" (the holdout grid at each
            offset of ``holdout_phases``: one run per phase, the same test views for every
            method within a phase).
        holdout_every: Test-view spacing of the holdout protocols.
        holdout_offset: Position of the first test view (0: the LLFF convention, views
            0, 8, 16...; 4: views 4, 12, 20..., the same spacing in the other phase).
        holdout_phases: The offsets of "holdout-phases" (at least 4, distinct, each below
            ``holdout_every``).
        variants: Capture stress variants of the pool ("clean", "pause", "blur",
            "exposure"; holdout protocols only: test views stay the clean originals).
        variant_seed: Seed of the variants' random choices.
        sfm: Options of the SfM run for scenes without poses (a video, an image folder;
            ``conmax3d.bench.harness.sfm_scene.SfMSceneOptions`` fields); its long side and
            matching also make the points of posed scenes that have none.
        long_side: Training / evaluation resolution (long side, pixels).
        select_long_side: Working resolution the selectors see.
        source_params: Extra keyword arguments of ``open_source`` (``downscale``...).
        data_dir: Folder relative scene paths are resolved against (None:
            ``$CONMAX3D_DATA``, else the current directory).
        lpips: LPIPS networks to report ("alex", "vgg").
        points: Point initialisation ("auto", "colmap", "random"; see bench.scenes). Unless
            "random", a posed scene without points gets points triangulated with its
            cameras (bench.harness.posed_points).
        max_points: Cap on the initial points (seeded subset), None: all.
        threads: CPU threads for the backend (None: torch's default).
        cache_dir: Selector cache (None: the default cache folder).
        save_renders: Write the test renders as PNG.
        train_from: ``"folder"``: the picks are written as a COLMAP project and read back
            through the COLMAP loader before training (bench.harness.train_folder), as a
            user trains from an exported folder; ``"memory"``: the frames are handed to the
            trainer directly (how the oldest records were made).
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
    holdout_offset: int = 0
    holdout_phases: list[int] = field(default_factory=lambda: [0, 2, 4, 6])
    variants: list[str] = field(default_factory=lambda: ["clean"])
    variant_seed: int = 0
    sfm: dict[str, Any] = field(default_factory=dict)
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
    train_from: str = "folder"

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
            "holdout_phases",
            "variants",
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
        check_int("holdout_offset", self.holdout_offset, low=0, high=self.holdout_every - 1)
        if self.protocol == "holdout-phases":
            self.holdout_phases = [
                check_int("holdout_phase", p, low=0, high=self.holdout_every - 1)
                for p in self.holdout_phases
            ]
        if self.protocol == "holdout-phases" and len(set(self.holdout_phases)) < 4:
            raise UsageError(
                "holdout-phases needs at least 4 distinct holdout_phases, "
                f"got {self.holdout_phases}"
            )
        for v in self.variants:
            check_choice("variant", v, VARIANTS)
        if len(set(self.variants)) != len(self.variants):
            raise UsageError(f"variants are listed twice: {self.variants}")
        if self.protocol == "complement" and self.variants != ["clean"]:
            raise UsageError(
                "stress variants need a holdout protocol (their test views are the clean "
                "originals); use protocol 'holdout' or 'holdout-phases'"
            )
        check_int("variant_seed", self.variant_seed, low=0)
        check_choice("train_from", self.train_from, TRAIN_FROM)
        self.sfm_options()  # fail on bad SfM options before any work
        check_int("long_side", self.long_side, low=16)
        check_int("select_long_side", self.select_long_side, low=16)
        if self.iterations is not None:
            check_int("iterations", self.iterations, low=1)
        for m in self.methods:
            selector, at, label = m.partition("@")
            if at and not (selector and label):
                raise UsageError(f"method variant {m!r} must read 'selector@label'")
        unknown_params = set(self.method_params) - set(self.methods)
        if unknown_params:
            listed = ", ".join(sorted(unknown_params))
            raise UsageError(f"method_params names methods not in the config: {listed}")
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
        sfm = data.get("sfm")
        if isinstance(sfm, dict) and isinstance(sfm.get("pins"), str) and sfm["pins"]:
            # Pinned SfM models travel with the configs that use them, wherever the run starts.
            data["sfm"] = {**sfm, "pins": str((p.parent / sfm["pins"]).resolve())}
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def ks_for(self, scene: str) -> list[int]:
        """The budgets of ``scene`` (a scene entry or its folder name)."""
        return self.scene_ks.get(scene_name(scene), self.ks)

    def sfm_options(self) -> SfMSceneOptions:
        """The SfM options of pose-free scenes (``sfm``), validated."""
        from conmax3d.bench.harness.sfm_scene import SfMSceneOptions

        try:
            return SfMSceneOptions(**self.sfm)
        except TypeError as exc:
            raise UsageError(f"invalid sfm options {self.sfm}: {exc}") from None

    def triangulation_options(self) -> TriangulationOptions:
        """How posed scenes without points are triangulated: the ``sfm`` options' long
        side and matching (the same SfM step as for pose-free scenes)."""
        from conmax3d.bench.harness.posed_points import TriangulationOptions

        o = self.sfm_options()
        return TriangulationOptions(
            max_side=o.long_side, exhaustive_max=o.exhaustive_max, seq_overlap=o.seq_overlap
        )

    def phases(self) -> list[int | None]:
        """The holdout offsets a run is repeated at (None: one run, no phase)."""
        return list(self.holdout_phases) if self.protocol == "holdout-phases" else [None]

    def seeds_for(self, method: str) -> list[int]:
        return self.seeds if method in self.seeded_methods else self.seeds[:1]

    def resolved_backend_params(self) -> dict[str, Any]:
        params = dict(self.backend_params)
        if self.iterations is not None:
            params.setdefault("iterations", self.iterations)
        return params


@dataclass(frozen=True)
class RunSpec:
    """One benchmark run (``scene`` is ``<scene>@<variant>`` for a stress variant;
    ``phase`` is the holdout offset of the "holdout-phases" protocol)."""

    scene: str
    method: str
    k: int
    seed: int
    trainer_seed: int
    backend: str
    phase: int | None = None

    def folder(self, results_dir: Path) -> Path:
        phase = "" if self.phase is None else f"_p{self.phase}"
        return (
            results_dir
            / self.scene
            / self.method
            / f"k{self.k}"
            / f"s{self.seed}t{self.trainer_seed}_{self.backend}{phase}"
        )


def variant_scene(scene: str, variant: str) -> str:
    """Results-folder name of a scene under a variant: ``beer`` / ``beer@blur``."""
    return scene if variant == "clean" else f"{scene}@{variant}"


def selector_name(method: str) -> str:
    """The registered selector of a method entry: ``"conmax3d@strata"`` -> ``"conmax3d"``."""
    return method.split("@", 1)[0]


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
        for variant in config.variants:
            name = variant_scene(scene_name(scene), variant)
            for method in config.methods:
                for k in config.ks_for(scene):
                    for seed in config.seeds_for(method):
                        for ts in config.trainer_seeds:
                            for ph in config.phases():
                                runs.append(RunSpec(name, method, k, seed, ts, config.backend, ph))
    return runs


def holdout_split(names: Sequence[str], every: int, offset: int = 0) -> tuple[list[int], list[int]]:
    """``(pool, test)`` indices: every ``every``-th frame by sorted name, from position
    ``offset``, is a test view."""
    order = sorted(range(len(names)), key=lambda i: names[i])
    test = sorted(order[offset::every])
    tset = set(test)
    return [i for i in range(len(names)) if i not in tset], test
