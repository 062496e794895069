"""``--sfm``: a COLMAP model of the picks, for an input that has none.

The project's pycolmap SfM (:func:`conmax3d.selectors.sfm.run_sfm`, its workspace cached
by the picks' content) reconstructs the picked frames at SfM's working size; the largest
model is written to ``sparse/0`` with the image names of ``images/`` and cameras rescaled
to the size of those files. Picks that do not register are named in a warning (and in
selection.json's ``warnings``): they are in ``images/`` but not in the model.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from conmax3d.errors import InputError
from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)


def write_sfm_model(
    picks: FrameSet, folder: Path, *, cache_dir: str | os.PathLike[str] | None = None
) -> list[str]:
    """Run SfM on the picked frames and write ``folder/sparse/0`` (``folder/images`` holds
    the picks' files).

    Returns:
        The warnings for selection.json: one naming the picks that did not register, or
        none (also logged).

    Raises:
        InputError: pycolmap is not installed.
    """
    try:
        import pycolmap
    except ImportError:
        raise InputError("--sfm needs pycolmap: pip install pycolmap") from None
    from PIL import Image

    from conmax3d.selectors.sfm import SfMOptions, run_sfm, sfm_workspace_key, workspace_for
    from conmax3d.sources.colmap_model import quiet_colmap, restrict_model

    opts = SfMOptions()
    root = None if cache_dir is None else Path(cache_dir)
    workspace, tmp = workspace_for(sfm_workspace_key(picks, opts), root, None)
    names = [r.name for r in picks.records]
    try:
        info = run_sfm(picks, workspace, opts)
        model = workspace / "model"
        missing = list(names)
        if model.is_dir():
            with quiet_colmap():
                rec = pycolmap.Reconstruction(str(model))
            with Image.open(folder / "images" / names[0]) as im:
                size = im.size
            keep = {f"frame_{j:05d}.png": n for j, n in enumerate(names)}
            missing = restrict_model(rec, keep, size)
            out = folder / "sparse" / "0"
            out.mkdir(parents=True)
            rec.write(str(out))
    finally:
        if tmp is not None:
            tmp.cleanup()
    log.info(
        "sfm: %d of %d picks registered (%d models, %.1f s%s)",
        len(names) - len(missing),
        len(names),
        info["n_models"],
        info["seconds"],
        ", cached" if info.get("cached") else "",
    )
    if missing:
        msg = (
            f"{len(missing)} of {len(names)} picks did not register in SfM and are not in "
            f"sparse/0: {', '.join(missing[:10])}{' ...' if len(missing) > 10 else ''}"
        )
        log.warning("%s", msg)
        return [msg]
    return []
