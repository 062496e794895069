"""The ``conmax3d`` command: a thin layer over the library.

Exit codes: 0 success, 2 usage error, 1 failure. Errors print one line; ``--debug`` shows
the traceback.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from conmax3d._version import __version__
from conmax3d.errors import ConMax3DError, UsageError
from conmax3d.parallel.allocator import keep_freed_memory
from conmax3d.pipeline.select import (
    AUTO_COVERAGE,
    AUTO_K_MAX,
    AUTO_K_MIN,
    DEFAULT_METHOD,
    DEFAULT_VIDEO_FRAMES,
)

log = logging.getLogger("conmax3d")


#: What a stage's bar counts (every other stage counts frames).
_UNITS = {"train": "it", "bench": "run", "report": "step"}


class _Bars:
    """Turns progress callbacks into tqdm bars, one per stage (each with the time left);
    plain lines when stderr is not a terminal (:mod:`conmax3d.progress_lines`)."""

    def __init__(self, enabled: bool) -> None:
        from conmax3d.progress_lines import ProgressLines

        self.enabled = enabled
        self.bars: dict[str, Any] = {}
        self.lines = None if sys.stderr.isatty() else ProgressLines(sys.stderr)

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.lines is not None:
            self.lines(stage, done, total)
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(
                total=total,
                desc=f"{stage:>8}",
                unit=_UNITS.get(stage, "frame"),
                leave=True,
                dynamic_ncols=True,
                file=sys.stderr,
            )
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
            self.bars.pop(stage, None)


def _add_select(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "select",
        help="select k frames of a video, image folder or scene",
        description="Select the k best frames for 3D reconstruction.",
    )
    p.add_argument(
        "input",
        nargs="?",
        help="video file, image folder, LLFF/COLMAP/nerfstudio folder (omit with --demo)",
    )
    p.add_argument(
        "-k",
        type=_k_value,
        default=10,
        help="number of frames to select (default 10), or `auto`: the smallest k whose view "
        "coverage reaches --coverage, within --k-min/--k-max",
    )
    p.add_argument("--out", "-o", required=True, help="output folder (must be new or empty)")
    p.add_argument(
        "--demo",
        action="store_true",
        help="use a generated synthetic scene (works offline on a fresh machine)",
    )
    p.add_argument(
        "--method",
        default=DEFAULT_METHOD,
        help=f"selector (default {DEFAULT_METHOD}: concepts plus pose-free viewpoint; "
        "conmax3d-concepts: "
        "concepts alone); see `conmax3d list`",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    a = p.add_argument_group("-k auto")
    a.add_argument(
        "--coverage",
        type=float,
        default=AUTO_COVERAGE,
        help=f"view-coverage target of -k auto (default {AUTO_COVERAGE})",
    )
    a.add_argument("--k-min", type=int, default=AUTO_K_MIN, help=f"default {AUTO_K_MIN}")
    a.add_argument("--k-max", type=int, default=AUTO_K_MAX, help=f"default {AUTO_K_MAX}")
    r = p.add_argument_group("registration (sparse SfM with pycolmap on the picks)")
    r.add_argument(
        "--check-registration",
        action="store_true",
        help="report which picks would not register in one model",
    )
    r.add_argument(
        "--ensure-registrable",
        action="store_true",
        help="bridge picks that would not register with frames halfway to a registered "
        "pick: added within k + --margin, swapped beyond",
    )
    r.add_argument(
        "--margin",
        type=int,
        default=None,
        help="--ensure-registrable: frames it may add beyond k (default ceil(k/4))",
    )
    g = p.add_argument_group("features (ConMax3D)")
    g.add_argument("--segmenter", default=None, help="felzenszwalb (default), slic or sam")
    g.add_argument("--sam-checkpoint", default=None, help="SAM checkpoint path (--segmenter sam)")
    g.add_argument(
        "--sam-model",
        default=None,
        choices=["vit_b", "vit_l", "vit_h"],
        help="SAM backbone of the checkpoint (--segmenter sam; default vit_b)",
    )
    g.add_argument("--embedder", default=None, help="efficientnet (default) or color")
    g.add_argument("--embed-mode", choices=["crop", "pool"], help="efficientnet: crop or pooled")
    _add_selector_params(p)
    s = p.add_argument_group(
        "input",
        f"a video with none of --every/--fps/--max-frames is sampled at most "
        f"{DEFAULT_VIDEO_FRAMES} frames, evenly over the clip",
    )
    s.add_argument("--long-side", type=int, default=504, help="working resolution (default 504)")
    s.add_argument("--downscale", type=int, default=None, help="LLFF: use images_N")
    s.add_argument("--every", type=int, default=None, help="video: keep every N-th frame")
    s.add_argument("--fps", type=float, default=None, help="video: sample at this frame rate")
    s.add_argument(
        "--max-frames",
        type=int,
        default=None,
        help=f"video: at most this many (default {DEFAULT_VIDEO_FRAMES} when no sampling "
        "option is given)",
    )
    o = p.add_argument_group("output")
    o.add_argument("--link", action="store_true", help="symlink the images instead of copying")
    o.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    o.add_argument(
        "--export",
        choices=["nerfstudio", "colmap", "llff", "all"],
        default=None,
        help="what to write besides images/ and image_list.txt: transforms.json "
        "(nerfstudio), sparse/0 (colmap), poses_bounds.npy (llff); default: every one "
        "the input can give",
    )
    o.add_argument(
        "--sfm",
        action="store_true",
        help="run SfM (pycolmap) on the picks to write sparse/0 for an input without a "
        "COLMAP model; says which picks did not register",
    )
    o.add_argument(
        "--report",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write report.html (default on)",
    )
    o.add_argument("--cache", default=None, help="cache folder (default ~/.cache/conmax3d)")
    o.add_argument("--no-cache", action="store_true", help="disable the cache")
    _add_executor_flags(p)


def _k_value(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or auto, not {text!r}") from None


def _add_executor_flags(p: argparse.ArgumentParser) -> None:
    x = p.add_argument_group("compute")
    x.add_argument(
        "--executor",
        default="local",
        choices=["local", "ray"],
        help="where per-item work runs: local processes (default) or a Ray cluster",
    )
    x.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local: worker processes (select: one per core by default; bench: 1, since "
        "each training uses every core; 1: this process only); ray: CPUs of the local Ray "
        "instance it starts",
    )
    x.add_argument(
        "--ray-address",
        default=None,
        help="--executor ray: cluster address (auto, ray://HEAD:10001); default a local Ray",
    )


def _executor(a: argparse.Namespace, *, default_workers: int = 0) -> Any:
    from conmax3d.parallel import make_executor

    if a.ray_address and a.executor != "ray":
        raise UsageError("--ray-address needs --executor ray")
    params: dict[str, Any] = {"workers": default_workers if a.workers is None else a.workers}
    if a.executor == "ray":
        params["address"] = a.ray_address
    return make_executor(a.executor, **params)


#: Options the select command spells itself (the features group and the input options).
_OWN = {"segmenter", "embedder", "segmenter_params", "embedder_params"}


def _add_selector_params(p: argparse.ArgumentParser) -> None:
    """One option per scalar field of the registered selectors, derived from the dataclasses.

    Every option defaults to None, which leaves the selector's own default; a selector that
    has no such field refuses it by name. The defaults: `conmax3d list --params METHOD`.
    """
    from conmax3d.params import cli_parser, union_of_scalars
    from conmax3d.registry import SELECTORS, plain_text

    g = p.add_argument_group(
        "selector parameters",
        "experimental levers, from the selectors' fields; each selector's defaults: "
        "`conmax3d list --params METHOD`",
    )
    factories = [(n, SELECTORS.get(n)) for n in SELECTORS.names()]
    for param, takers in union_of_scalars(factories):
        if param.name in _OWN:
            continue
        text = plain_text(param.help.split(". ")[0].rstrip("."))
        g.add_argument(
            param.flag,
            dest=f"param_{param.name}",
            type=cli_parser(param.type),
            default=None,
            metavar=param.name.upper(),
            help=f"{text} [{', '.join(takers)}]",
        )
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any selector parameter, the value read as in TOML (repeatable)",
    )


def _selector_params(a: argparse.Namespace) -> dict[str, Any]:
    """The selector options given; a selector that does not take one refuses it by name."""
    from conmax3d.params import parse_assignments

    params: dict[str, Any] = {}
    seg: dict[str, Any] = {}
    if a.sam_checkpoint:
        seg["checkpoint"] = a.sam_checkpoint
    if a.sam_model:
        seg["model"] = a.sam_model
    if a.segmenter:
        params["segmenter"] = a.segmenter
    if seg:
        params["segmenter_params"] = seg
    if a.embedder:
        params["embedder"] = a.embedder
    if a.embed_mode:
        params["embedder_params"] = {"mode": a.embed_mode}
    for key, value in vars(a).items():
        if key.startswith("param_") and value is not None:
            params[key[len("param_") :]] = value
    params.update(parse_assignments(a.set))
    return params


def _summary(sel: Any, out: Path) -> str:
    st, tm = sel.result.stats, sel.timings
    lines = [
        f"selected {len(sel.indices)} of {len(sel.frames)} frames ({sel.result.method}) -> {out}"
    ]
    if "coverage" in st:
        lines.append(f"  coverage reached: {100 * st['coverage']:.1f}% of what all frames cover")
    if "n_concepts" in st:
        lines.append(
            f"  concepts: {st['n_concepts']}, outlier segments: "
            f"{100 * st['outlier_fraction']:.0f}% of {st['n_segments']}"
        )
    if sel.k_auto:
        lines.append(f"  k = {sel.k_auto['k']}: {sel.k_auto['rule']}")
    if sel.registration:
        chk = sel.registration["checks"]
        lines.append(
            "  registered (sparse SfM on the picks): "
            + " -> ".join(f"{100 * c['registered_fraction']:.0f}%" for c in chk)
        )
    lines.append("  time: " + ", ".join(f"{k} {v:.1f}s" for k, v in tm.items()))
    lines.append("  frames: " + " ".join(sel.names))
    return "\n".join(lines)


def cmd_select(a: argparse.Namespace) -> int:
    from conmax3d.cache import default_cache_dir
    from conmax3d.outputs.write import check_output_folder
    from conmax3d.pipeline import select

    if a.demo == bool(a.input):
        raise UsageError("give either an INPUT or --demo")
    source = a.input
    if a.demo:
        from conmax3d.sources.synthetic import default_demo_dir

        source = default_demo_dir()
    out = Path(a.out)
    check_output_folder(out, overwrite=a.overwrite, source=source)
    bars = _Bars(enabled=not a.quiet)
    sel = select(
        source,
        a.k,
        method=a.method,
        params=_selector_params(a),
        seed=a.seed,
        cache_dir=a.cache,
        use_cache=not a.no_cache,
        long_side=a.long_side,
        downscale=a.downscale,
        every=a.every,
        fps=a.fps,
        max_frames=a.max_frames,
        coverage=a.coverage,
        k_min=a.k_min,
        k_max=a.k_max,
        registration=_registration_mode(a),
        margin=a.margin,
        progress=bars,
        executor=_executor(a),
        export=a.export,
        sfm=a.sfm,
    )
    # The report is written into the temporary output, so an interrupt leaves no half output.
    finish = _report_into if a.report else None
    sel.save(
        out,
        link=a.link,
        overwrite=a.overwrite,
        finish=finish,
        export=a.export,
        sfm=a.sfm,
        cache_dir=None if a.no_cache else a.cache or default_cache_dir(),
    )
    if a.report and (out / "report.html").is_file():
        log.info("report: %s", out / "report.html")
    print(_summary(sel, out))
    return 0


def _registration_mode(a: argparse.Namespace) -> str:
    if a.margin is not None and not a.ensure_registrable:
        raise UsageError("--margin needs --ensure-registrable")
    if a.ensure_registrable:
        return "ensure"
    return "check" if a.check_registration else "off"


def _report_into(tmp: Path) -> None:
    """Write the report into a not yet published output; a failing report costs only itself."""
    import shutil

    try:
        _write_report(tmp, ())
    except Exception as exc:  # the selection is still worth saving
        log.warning(
            "report not written (%s: %s); run `conmax3d report` later", type(exc).__name__, exc
        )
        (tmp / "report.html").unlink(missing_ok=True)
        shutil.rmtree(tmp / "report", ignore_errors=True)


def _write_report(run_dir: Path, explain: Sequence[str]) -> Path | None:
    try:
        from conmax3d.explain import write_report
    except ImportError:
        log.warning("the report module is not available in this installation")
        return None
    return write_report(run_dir, explain=tuple(explain))


def cmd_report(a: argparse.Namespace) -> int:
    run = Path(a.run_dir)
    if not (run / "selection.json").is_file():
        raise ConMax3DError(f"{run} is not a selection folder (no selection.json)")
    path = _write_report(run, a.explain or ())
    if path is not None:
        print(path)
    return 0


def cmd_list(a: argparse.Namespace) -> int:
    from conmax3d.registry import EMBEDDERS, SEGMENTERS, SELECTORS

    if a.params:
        from conmax3d.params import describe

        print(describe(SELECTORS.resolve(a.params), SELECTORS.get(a.params)))
        return 0
    registries = [SELECTORS, SEGMENTERS, EMBEDDERS]
    try:
        from conmax3d.bench.splat.base import BACKENDS
    except ImportError:  # an installation without the bench
        pass
    else:
        registries.append(BACKENDS)
    for n, reg in enumerate(registries):
        try:
            names = [*reg.names(), *reg.aliases()]
        except ImportError:
            names = []
        if reg is SELECTORS:  # the default first, so that it is what a reader sees first
            names.sort(key=lambda name: name != DEFAULT_METHOD)
        print(("\n" if n else "") + f"{reg.role}s:")
        for name in names:
            print(f"  {name:<18} {reg.describe(name)}")
    print("\nparameters and defaults of a selector: conmax3d list --params METHOD")
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from conmax3d.bench.harness import run as harness
    from conmax3d.parallel import Resources

    if a.config == "summarize":
        if not a.results:
            raise UsageError("usage: conmax3d bench summarize RESULTS_DIR")
        from conmax3d.bench.harness.summarize import summarize

        print(summarize(Path(a.results)))
        return 0
    from conmax3d.bench.harness.summarize import summarize

    cfg = harness.BenchConfig.load(Path(a.config))
    if a.data_dir:
        cfg.data_dir = a.data_dir
    results = Path(a.results or "bench_results")
    runs = harness.run_bench(
        cfg,
        results,
        overwrite=a.overwrite,
        progress=_Bars(not a.quiet),
        # Trainings use every core themselves: locally they run one after another.
        executor=_executor(a, default_workers=1),
        resources=Resources(cpus=a.task_cpus or float(cfg.threads or 1), gpus=a.task_gpus),
    )
    print(f"{len(runs)} runs in {results}; summary: {summarize(results)}")
    return 0


def _setup_logging(debug: bool) -> None:
    # The CLI owns the "conmax3d" logger's output; a new handler per call binds the current
    # sys.stderr (which tests capture).
    logger = logging.getLogger("conmax3d")
    for h in list(logger.handlers):
        if getattr(h, "_conmax3d_cli", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler._conmax3d_cli = True  # type: ignore[attr-defined]
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG if debug else logging.INFO)
    logger.propagate = False


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="conmax3d",
        description="conmax3d: pick the best k frames of a video or image folder for 3D "
        "reconstruction. `conmax3d COMMAND --help` for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"conmax3d {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_select(sub)
    r = sub.add_parser("report", help="write report.html for an existing selection folder")
    r.add_argument("run_dir", help="a `conmax3d select` output folder (has selection.json)")
    r.add_argument(
        "--explain",
        action="append",
        metavar="FRAME",
        help="also explain this frame (name or index); repeatable",
    )
    b = sub.add_parser("bench", help="run a reconstruction benchmark, or `bench summarize DIR`")
    b.add_argument("config", help="config file (TOML/YAML), or `summarize`")
    b.add_argument("results", nargs="?", help="results folder (default bench_results)")
    b.add_argument("--overwrite", action="store_true", help="rerun finished runs")
    b.add_argument(
        "--data-dir",
        default=None,
        help="folder relative scene paths resolve against (default $CONMAX3D_DATA)",
    )
    _add_executor_flags(b)
    b.add_argument("--task-cpus", type=float, default=None, help="CPUs per training task")
    b.add_argument("--task-gpus", type=float, default=0.0, help="GPUs per training task")
    ls = sub.add_parser("list", help="list the registered components")
    ls.add_argument(
        "--params", metavar="METHOD", help="print METHOD's parameters with their defaults"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args_list = list(sys.argv[1:] if argv is None else argv)
    # Global flags are accepted after the subcommand too (`conmax3d select ... --debug`).
    glob = [x for x in args_list if x in ("--debug", "--quiet", "-q")]
    rest = [x for x in args_list if x not in ("--debug", "--quiet", "-q")]
    try:
        a = parser.parse_args(glob + rest)
    except SystemExit as exc:
        return int(exc.code or 0)
    _setup_logging(a.debug)
    keep_freed_memory()
    handlers = {"select": cmd_select, "report": cmd_report, "list": cmd_list, "bench": cmd_bench}
    try:
        return handlers[a.command](a)
    except UsageError as exc:
        if a.debug:
            raise
        print(f"conmax3d: error: {exc}", file=sys.stderr)
        return 2
    except ConMax3DError as exc:
        if a.debug:
            raise
        print(f"conmax3d: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("conmax3d: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`conmax3d list | head`): stop quietly, as Unix tools do;
        # stdout is pointed at devnull so that the interpreter's final flush cannot fail.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # a bug, or an environment problem: still one line by default
        if a.debug:
            raise
        print(
            f"conmax3d: error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
