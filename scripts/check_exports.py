"""Load conmax3d output folders with the real parsers that train from them.

    python scripts/check_exports.py OUT_DIR [OUT_DIR ...]

For each folder, what it holds is loaded by:

* ``transforms.json``: nerfstudio's ``nerfstudio-data`` dataparser (``ns-train ... --data
  DIR nerfstudio-data``), ``get_dataparser_outputs`` for the train and val splits;
* ``sparse/0``: pycolmap (the model, and that its images are the files of ``images/``) and
  nerfstudio's ``colmap`` dataparser (train and val splits);
* ``poses_bounds.npy``: the LLFF convention (row ``r`` <-> ``r``-th sorted image of the
  folder the factor names), checked against conmax3d's own reader.

A parser that is not installed in this Python is reported as SKIP: nerfstudio lives in its
own venv (scripts/make_ns_venv.sh), pycolmap and conmax3d in the project's. One line per
check: ``OK|FAIL|SKIP <folder> <check>: <details>``; the exit status is 1 when one fails.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path


def _missing(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return True
    return False


def ns_data(d: Path) -> str:
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    parser = NerfstudioDataParserConfig(data=d).setup()
    out = []
    for split in ("train", "val"):
        o = parser.get_dataparser_outputs(split=split)
        names = sorted(p.relative_to(d).as_posix() for p in o.image_filenames)
        assert all((d / n).is_file() for n in names), "an image does not exist"
        out.append(f"{split} {len(names)} images ({names[0]} ...), cameras {o.cameras.shape}")
    return "; ".join(out)


def ns_colmap(d: Path) -> str:
    from nerfstudio.data.dataparsers.colmap_dataparser import ColmapDataParserConfig

    parser = ColmapDataParserConfig(data=d, colmap_path=Path("sparse/0")).setup()
    out = []
    for split in ("train", "val"):
        o = parser.get_dataparser_outputs(split=split)
        pts = o.metadata.get("points3D_xyz")
        out.append(
            f"{split} {len(o.image_filenames)} images, cameras {o.cameras.shape}, "
            f"{0 if pts is None else len(pts)} points"
        )
    return "; ".join(out)


def colmap_model(d: Path) -> str:
    import pycolmap

    rec = pycolmap.Reconstruction(str(d / "sparse" / "0"))
    names = sorted(im.name for im in rec.images.values())
    files = sorted(p.name for p in (d / "images").iterdir())
    assert set(names) <= set(files), f"model images not in images/: {set(names) - set(files)}"
    from PIL import Image

    for im in rec.images.values():
        cam = rec.cameras[im.camera_id]
        with Image.open(d / "images" / im.name) as f:
            assert f.size == (cam.width, cam.height), f"{im.name}: {f.size} vs camera"
    return (
        f"{rec.num_reg_images()} registered of {len(files)} in images/, "
        f"{rec.num_points3D()} points, {rec.num_cameras()} cameras"
    )


def llff(d: Path) -> str:
    import numpy as np

    from conmax3d.sources.llff import open_llff, read_poses_bounds

    doc = json.loads((d / "selection.json").read_text())
    src = Path(doc["input"]["path"])
    full = np.load(src / "poses_bounds.npy")
    src_names = sorted(os.listdir(_image_dir(src)))
    pb = np.load(d / "poses_bounds.npy")
    out_names = sorted(os.listdir(_image_dir(d)))
    assert len(pb) == len(out_names), f"{len(pb)} rows for {len(out_names)} images"
    for r, n in enumerate(out_names):  # the LLFF convention: row r <-> r-th sorted name
        assert np.array_equal(pb[r], full[src_names.index(n)]), f"row {r} is not {n}'s"
    fs = open_llff(d, long_side=None)
    c2w, _, _ = read_poses_bounds(src / "poses_bounds.npy")
    for j, n in enumerate(fs.names):
        assert fs.cameras is not None
        assert np.allclose(fs.cameras.c2w[j], c2w[src_names.index(n)]), f"{n}: pose differs"
    return f"{len(pb)} rows in sorted-name order; conmax3d reopens {len(fs)} frames, same poses"


def _image_dir(root: Path) -> Path:
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("images_"))
    return dirs[0] if dirs else root / "images"


CHECKS: list[tuple[str, str, str, Callable[[Path], str]]] = [
    ("transforms.json", "nerfstudio-data", "nerfstudio", ns_data),
    ("sparse/0", "pycolmap", "pycolmap", colmap_model),
    ("sparse/0", "nerfstudio colmap", "nerfstudio", ns_colmap),
    ("poses_bounds.npy", "llff", "conmax3d", llff),
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--verbose", action="store_true", help="show the parsers' own output")
    a = ap.parse_args(argv)
    failed = 0
    for d in a.folders:
        for entry, name, module, check in CHECKS:
            if not (d / entry).exists():
                continue
            if _missing(module):
                print(f"SKIP {d} {name}: {module} is not installed in {sys.executable}")
                continue
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    msg = check(d)
                print(f"OK   {d} {name}: {msg}")
            except Exception as exc:  # every failure is reported, the next check still runs
                failed += 1
                print(f"FAIL {d} {name}: {type(exc).__name__}: {exc}")
                if a.verbose:
                    traceback.print_exc()
            if a.verbose and buf.getvalue():
                print(buf.getvalue())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
