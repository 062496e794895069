"""The ``select`` command's options, and the keyword arguments of :func:`select` they give.

One argparse group per concern of :func:`~conmax3d.pipeline.select.select` (``-k auto``,
registration, features, input, output), and one option per scalar field of the registered
selectors, derived from their dataclasses (:mod:`conmax3d.params`), so that a new field is
an option without a line here.
"""

from __future__ import annotations

import argparse
from typing import Any

from conmax3d.errors import UsageError
from conmax3d.parallel.options import add_executor_flags
from conmax3d.pipeline.select import (
    AUTO_COVERAGE,
    AUTO_K_MAX,
    AUTO_K_MIN,
    DEFAULT_METHOD,
    DEFAULT_VIDEO_FRAMES,
)


def add_select_parser(sub: argparse._SubParsersAction) -> None:
    """The ``select`` subcommand and its options."""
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
        type=k_value,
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
    add_selector_params(p)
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
    add_executor_flags(p)


def k_value(text: str) -> int | str:
    """``-k``: an integer or ``auto``."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or auto, not {text!r}") from None


#: Options the select command spells itself (the features group and the input options).
_OWN = {"segmenter", "embedder", "segmenter_params", "embedder_params"}


def add_selector_params(p: argparse.ArgumentParser) -> None:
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


def selector_params(a: argparse.Namespace) -> dict[str, Any]:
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


def registration_mode(a: argparse.Namespace) -> str:
    """``registration`` of :func:`select` from the registration options."""
    if a.margin is not None and not a.ensure_registrable:
        raise UsageError("--margin needs --ensure-registrable")
    if a.ensure_registrable:
        return "ensure"
    return "check" if a.check_registration else "off"


def select_kwargs(a: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`~conmax3d.pipeline.select.select` the options give
    (all but the progress callback and the executor, which the caller makes)."""
    return {
        "method": a.method,
        "params": selector_params(a),
        "seed": a.seed,
        "cache_dir": a.cache,
        "use_cache": not a.no_cache,
        "long_side": a.long_side,
        "downscale": a.downscale,
        "every": a.every,
        "fps": a.fps,
        "max_frames": a.max_frames,
        "coverage": a.coverage,
        "k_min": a.k_min,
        "k_max": a.k_max,
        "registration": registration_mode(a),
        "margin": a.margin,
        "export": a.export,
        "sfm": a.sfm,
    }
