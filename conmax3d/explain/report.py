"""``write_report``: one self-contained HTML page explaining a selection run.

The page (``run_dir/report.html``) and its images (``run_dir/report/``) open from disk: plain
HTML and CSS, no scripts, nothing fetched from the network. It reads only what the run
wrote (``selection.json``, ``artifacts/*.npz``, ``images/``) and never recomputes a stage.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Sequence
from pathlib import Path

from conmax3d.errors import UsageError, check_int
from conmax3d.explain import concept_sections as cs
from conmax3d.explain.htmlparts import FIG_DIR
from conmax3d.explain.page import Page
from conmax3d.explain.rundata import RunData, load_run
from conmax3d.explain.timeline import timeline_section
from conmax3d.progress import ProgressCallback, no_progress

log = logging.getLogger(__name__)


def _resolve(run: RunData, explain: Sequence[int | str]) -> list[int]:
    """Frame indices of ``explain`` items: a frame name, else an index (int or digits)."""
    names = run.names
    by_name = {n: i for i, n in enumerate(names)}
    out: list[int] = []
    for item in explain:
        if isinstance(item, str) and item in by_name:
            idx = by_name[item]
        elif isinstance(item, str) and not item.strip().lstrip("-").isdigit():
            raise UsageError(
                f"invalid explain={item!r}: expected a frame index in "
                f"[0, {len(names)}) or a frame name of the input"
            )
        else:
            value = int(item) if isinstance(item, str) else item
            idx = check_int("explain", value, low=0, high=len(names) - 1)
        if idx not in out:
            out.append(idx)
    return out


def write_report(
    run_dir: str | Path,
    *,
    explain: Sequence[int | str] = (),
    max_gallery: int = 30,
    gallery_examples: int = 8,
    max_explained: int = 40,
    max_strip: int = 300,
    seed: int = 0,
    progress: ProgressCallback = no_progress,
) -> Path:
    """Write ``run_dir/report.html`` (and its figures in ``run_dir/report/``) for a run.

    Args:
        run_dir: Output folder of a ``conmax3d select`` run.
        explain: Frames (indices or names) to explain besides the first ``max_explained``
            picks; a non-selected frame is compared against the whole selection.
        max_gallery: Concepts shown in the gallery (those in the most frames).
        gallery_examples: Example masks per concept row.
        max_explained: Picks explained with a difference-map figure, in pick order.
        max_strip: Picks shown in the strip of selected frames.
        seed: Seed of the subsample of the embedding-distance histogram.
        progress: Progress callback (stage "report").

    Returns:
        Path of the written ``report.html``.

    Raises:
        InputError: The folder holds no readable run.
        UsageError: A parameter or an ``explain`` frame is invalid.
    """
    max_gallery = check_int("max_gallery", max_gallery, low=0)
    gallery_examples = check_int("gallery_examples", gallery_examples, low=1)
    max_explained = check_int("max_explained", max_explained, low=0)
    max_strip = check_int("max_strip", max_strip, low=0)
    seed = check_int("seed", seed)
    if isinstance(explain, str | int):
        explain = [explain]
    run = load_run(run_dir)
    extra = _resolve(run, list(explain))
    fig_dir = run.run_dir / FIG_DIR
    if fig_dir.is_dir():  # figures of an earlier report of this run
        shutil.rmtree(fig_dir)
    fig_dir.mkdir(parents=True)
    page = Page(run, fig_dir)
    steps = [
        page.summary,
        page.curve,
        lambda: timeline_section(page),
        lambda: page.strip(max_strip),
        lambda: cs.explanations(page, extra, max_explained),
        lambda: cs.gallery(page, max_gallery, gallery_examples),
        lambda: cs.distances(page, seed),
        page.cameras,
    ]
    progress("report", 0, len(steps))
    for i, step in enumerate(steps, start=1):
        step()
        progress("report", i, len(steps))
    out = run.run_dir / "report.html"
    out.write_text(page.html(), encoding="utf-8")
    log.info("wrote %s", out)
    return out
