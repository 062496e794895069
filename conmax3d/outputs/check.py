"""Load conmax3d output folders with the real parsers that train from them.

    python scripts/check_exports.py OUT_DIR [OUT_DIR ...]

For each folder, what it holds is loaded by:

* ``transforms.json``: nerfstudio's ``nerfstudio-data`` dataparser (``ns-train ... --data
  DIR nerfstudio-data``), ``get_dataparser_outputs`` for the train and val splits; for a
  COLMAP input, also compared with what nerfstudio's own ``colmap_to_json`` (``ns-process-data``)
  writes from ``sparse/0``: the train frames' ``transform_matrix``, intrinsics and the
  ``sparse_pc.ply`` point count;
* ``sparse/0``: pycolmap (the model, and that its images are the files of ``images/``) and
  nerfstudio's ``colmap`` dataparser (train and val splits);
* ``poses_bounds.npy``: the LLFF convention (row ``r`` <-> ``r``-th sorted image of the
  folder the factor names), each row's pose against the input's camera as conmax3d reads it,
  and conmax3d's LLFF reader on the folder; an LLFF input's rows must equal its own, a COLMAP
  input that also has a ``poses_bounds.npy`` (LLFF's ``imgs2poses`` of its model) is
  compared with it.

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


def ns_colmap_to_json(d: Path) -> str:
    """transforms.json of a COLMAP input against nerfstudio's own conversion of sparse/0."""
    import tempfile

    from nerfstudio.process_data.colmap_utils import colmap_to_json

    ours = json.loads((d / "transforms.json").read_text())
    if not any("colmap_im_id" in f for f in ours["frames"]):
        return "not converted from a COLMAP model (no colmap_im_id): nothing to compare"
    with tempfile.TemporaryDirectory() as tmp:
        colmap_to_json(d / "sparse" / "0", Path(tmp))
        theirs = json.loads((Path(tmp) / "transforms.json").read_text())
        their_ply = _ply_points(Path(tmp) / theirs["ply_file_path"])
    assert ours["applied_transform"] == theirs["applied_transform"], "applied_transform"
    by_name = {Path(f["file_path"]).name: f for f in theirs["frames"]}
    train = [f for f in ours["frames"] if f["file_path"] in ours["train_filenames"]]
    assert {Path(f["file_path"]).name for f in train} == set(by_name), "other frames"
    keys = ("w", "h", "fl_x", "fl_y", "cx", "cy", "k1", "k2", "p1", "p2")
    d_pose = d_cam = 0.0
    for f in train:
        t = by_name[Path(f["file_path"]).name]
        diff = [
            abs(a - b)
            for ra, rb in zip(f["transform_matrix"], t["transform_matrix"], strict=True)
            for a, b in zip(ra, rb, strict=True)
        ]
        d_pose = max(d_pose, *diff)
        for k in keys:
            d_cam = max(d_cam, abs(f.get(k, ours.get(k, 0.0)) - t.get(k, theirs.get(k, 0.0))))
    import numpy as np

    our_ply = _ply_points(d / ours["ply_file_path"])
    assert len(our_ply) == len(their_ply), f"ply: {len(our_ply)} points, theirs {len(their_ply)}"
    # the same points, in any order: each axis's sorted values agree (theirs print 6 decimals)
    d_ply = float(np.abs(np.sort(our_ply, axis=0) - np.sort(their_ply, axis=0)).max())
    assert d_pose < 1e-9 and d_cam < 1e-9 and d_ply < 1e-5, (d_pose, d_cam, d_ply)
    return (
        f"{len(train)} train frames as colmap_to_json writes them: transform_matrix max diff "
        f"{d_pose:.1e}, intrinsics {d_cam:.1e}; ply {len(our_ply)} points as theirs "
        f"(max diff {d_ply:.1e})"
    )


def _ply_points(path: Path):
    """``(n, 3)`` vertex positions of an ascii PLY or a binary one of float x, y, z and
    uchar red, green, blue (the two layouts compared here)."""
    import numpy as np

    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode("ascii").splitlines()
    n = next(int(line.split()[2]) for line in head if line.startswith("element vertex"))
    if "format ascii 1.0" in head:
        rows = data[end:].decode("ascii").split()
        return np.asarray(rows, dtype=np.float64).reshape(n, 6)[:, :3]
    rec = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)])
    return np.frombuffer(data, dtype=rec, count=n, offset=end)["xyz"].astype(np.float64)


def llff(d: Path) -> str:
    import numpy as np

    from conmax3d.sources import open_source
    from conmax3d.sources.llff import llff_to_opencv, open_llff

    doc = json.loads((d / "selection.json").read_text())
    src, kind = Path(doc["input"]["path"]), doc["input"]["kind"]
    before = open_source(src, kind=kind, long_side=None)
    assert before.cameras is not None, "the input has no cameras"
    at = {n: i for i, n in enumerate(before.names)}
    pb = np.load(d / "poses_bounds.npy")
    out_names = sorted(os.listdir(_image_dir(d)))
    assert len(pb) == len(out_names), f"{len(pb)} rows for {len(out_names)} images"
    rows = llff_to_opencv(pb[:, :15].reshape(-1, 3, 5))
    for r, n in enumerate(out_names):  # the LLFF convention: row r <-> r-th sorted name
        assert np.allclose(rows[r], before.cameras.c2w[at[n]], atol=1e-9), f"row {r} is not {n}'s"
    fs = open_llff(d, long_side=None)
    assert fs.cameras is not None
    for j, n in enumerate(fs.names):
        assert np.allclose(fs.cameras.c2w[j], before.cameras.c2w[at[n]]), f"{n}: pose differs"
        fx, fx0 = fs.cameras.K[j, 0, 0], before.cameras.K[at[n], 0, 0]
        assert abs(fx / fx0 - 1) < 1e-6, f"{n}: focal {fx} vs {fx0}"
    msg = f"{len(pb)} rows in sorted-name order; conmax3d reopens {len(fs)} frames, same cameras"
    if (src / "poses_bounds.npy").is_file():
        full = np.load(src / "poses_bounds.npy")
        src_names = sorted(os.listdir(_image_dir(src)))
        ref = full[[src_names.index(n) for n in out_names]]
        if kind == "llff":
            assert np.array_equal(pb, ref), "rows differ from the input's"
        else:  # a COLMAP input that also has LLFF's own poses_bounds.npy of its model
            poses = np.abs(
                pb[:, :15].reshape(-1, 3, 5)[:, :, :4] - ref[:, :15].reshape(-1, 3, 5)[:, :, :4]
            )
            msg += (
                f"; vs the input's poses_bounds.npy: poses {poses.max():.1e}, bounds "
                f"{np.abs(pb[:, 15:] - ref[:, 15:]).max():.1e}, hwf "
                f"{np.abs(pb[:, 4:15:5] - ref[:, 4:15:5]).max():.3g}"
            )
    return msg


def _image_dir(root: Path) -> Path:
    dirs = sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("images_"))
    return dirs[0] if dirs else root / "images"


CHECKS: list[tuple[str, str, str, Callable[[Path], str]]] = [
    ("transforms.json", "nerfstudio-data", "nerfstudio", ns_data),
    ("sparse/0", "pycolmap", "pycolmap", colmap_model),
    ("sparse/0", "nerfstudio colmap", "nerfstudio", ns_colmap),
    ("transforms.json+sparse/0", "nerfstudio colmap_to_json", "nerfstudio", ns_colmap_to_json),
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
            if not all((d / e).exists() for e in entry.split("+")):
                continue
            if _missing(module):
                print(f"SKIP {d} {name}: {module} is not installed in {sys.executable}")
                continue
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    msg = check(d)
                print(f"OK   {d} {name}: {msg}")
            except ImportError as exc:  # e.g. pycolmap, to open a COLMAP input
                print(f"SKIP {d} {name}: {exc.name} is not installed in {sys.executable}")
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
