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

from conmax3d._version import __version__
from conmax3d.errors import ConMax3DError, UsageError
from conmax3d.outputs import check
from conmax3d.parallel.allocator import keep_freed_memory
from conmax3d.parallel.options import add_executor_flags, executor_from_flags
from conmax3d.pipeline.select import DEFAULT_METHOD
from conmax3d.pipeline.select_options import add_select_parser, select_kwargs
from conmax3d.progress_bars import ProgressBars

log = logging.getLogger("conmax3d")


def cmd_select(a: argparse.Namespace) -> int:
    from conmax3d.cache import default_cache_dir
    from conmax3d.outputs.write import check_output_folder
    from conmax3d.pipeline import select
    from conmax3d.pipeline.summary import summary

    if a.demo == bool(a.input):
        raise UsageError("give either an INPUT or --demo")
    source = a.input
    if a.demo:
        from conmax3d.sources.synthetic import default_demo_dir

        source = default_demo_dir()
    out = Path(a.out)
    check_output_folder(out, overwrite=a.overwrite, source=source)
    bars = ProgressBars(enabled=not a.quiet)
    sel = select(source, a.k, **select_kwargs(a), progress=bars, executor=executor_from_flags(a))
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
    print(summary(sel, out))
    return 0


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
        progress=ProgressBars(not a.quiet),
        # Trainings use every core themselves: locally they run one after another.
        executor=executor_from_flags(a, default_workers=1),
        resources=Resources(cpus=a.task_cpus or float(cfg.threads or 1), gpus=a.task_gpus),
    )
    print(f"{len(runs)} runs in {results}; summary: {summarize(results)}")
    return 0


def _bench_table_parser() -> argparse.ArgumentParser:
    from conmax3d.bench.harness import table

    p = argparse.ArgumentParser(
        prog="conmax3d bench table",
        description="One markdown table of the finished benchmark runs in results folders.",
    )
    _add_global_flags(p)
    table.add_arguments(p)
    p.set_defaults(command="bench table", handler=table.run)
    return p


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


def _add_global_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="conmax3d",
        description="conmax3d: pick the best k frames of a video or image folder for 3D "
        "reconstruction. `conmax3d COMMAND --help` for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"conmax3d {__version__}")
    _add_global_flags(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    add_select_parser(sub)
    r = sub.add_parser("report", help="write report.html for an existing selection folder")
    r.add_argument("run_dir", help="a `conmax3d select` output folder (has selection.json)")
    r.add_argument(
        "--explain",
        action="append",
        metavar="FRAME",
        help="also explain this frame (name or index); repeatable",
    )
    b = sub.add_parser(
        "bench",
        help="run a reconstruction benchmark, or `bench summarize DIR`, `bench table FOLDER...`",
    )
    b.add_argument(
        "config",
        help="config file (TOML/YAML), `summarize`, or `table` (`conmax3d bench table --help`)",
    )
    b.add_argument("results", nargs="?", help="results folder (default bench_results)")
    b.add_argument("--overwrite", action="store_true", help="rerun finished runs")
    b.add_argument(
        "--data-dir",
        default=None,
        help="folder relative scene paths resolve against (default $CONMAX3D_DATA)",
    )
    add_executor_flags(b)
    b.add_argument("--task-cpus", type=float, default=None, help="CPUs per training task")
    b.add_argument("--task-gpus", type=float, default=0.0, help="GPUs per training task")
    c = sub.add_parser(
        "check",
        help="load output folders with the parsers that train from them",
        description="Load output folders with the parsers that train from them: nerfstudio's "
        "dataparsers (in --ns-python), pycolmap, the original 3DGS loader's conventions, "
        "LLFF's. One OK/NOTE/FAIL/SKIP line per check; exit status 1 when one fails.",
    )
    check.add_arguments(c)
    c.set_defaults(handler=check.run)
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
        if rest[:2] == ["bench", "table"]:  # its own options: `bench` takes a config
            a = _bench_table_parser().parse_args(glob + rest[2:])
        else:
            a = parser.parse_args(glob + rest)
    except SystemExit as exc:
        return int(exc.code or 0)
    _setup_logging(a.debug)
    keep_freed_memory()
    handlers = {"select": cmd_select, "report": cmd_report, "list": cmd_list, "bench": cmd_bench}
    try:
        return (getattr(a, "handler", None) or handlers[a.command])(a)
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
