"""Load conmax3d output folders with the real parsers that train from them.

    conmax3d check OUT_DIR [OUT_DIR ...] [--ns-python PATH]

For each folder, what it holds is loaded by:

* ``transforms.json``: nerfstudio's ``nerfstudio-data`` dataparser (``ns-train ... --data
  DIR nerfstudio-data``), ``get_dataparser_outputs`` for the train and val splits; for a
  COLMAP input, also compared with what nerfstudio's own ``colmap_to_json`` (``ns-process-data``)
  writes from ``sparse/0``: the train frames' ``transform_matrix``, intrinsics and the
  ``sparse_pc.ply`` point count;
* ``sparse/0``: pycolmap (the model, and that its images are the files of ``images/``),
  the conventions of the original 3D Gaussian Splatting loader (below) and nerfstudio's
  ``colmap`` dataparser (train and val splits);
* ``poses_bounds.npy``: the LLFF convention (row ``r`` <-> ``r``-th sorted image of the
  folder the factor names), each row's pose against the input's camera as conmax3d reads it,
  and conmax3d's LLFF reader on the folder; an LLFF input's rows must equal its own, a COLMAP
  input that also has a ``poses_bounds.npy`` (LLFF's ``imgs2poses`` of its model) is
  compared with it.

The 3DGS check reads ``sparse/0`` as the reference implementation's ``readColmapSceneInfo``:
each image opens as ``images/<basename of its name>`` at its camera's size, the Gaussians
start from ``points3D.ply`` (or ``.bin``/``.txt``), and the cameras must be undistorted
``PINHOLE``/``SIMPLE_PINHOLE``; a distorted model (an SfM run's ``SIMPLE_RADIAL``, which
nerfstudio and gsplat read) is a ``NOTE``, not a failure: undistort the images first.

nerfstudio lives in its own venv (scripts/make_ns_venv.sh), pycolmap and conmax3d in the
project's: the nerfstudio checks run in the Python of ``--ns-python`` or
``CONMAX3D_NS_PYTHON``, which runs this file as a script (importing nothing of conmax3d);
without one, here if nerfstudio is installed. A check whose parser is missing is a SKIP.
One line per check, ``OK|NOTE|FAIL|SKIP <folder> <check>: <details>``, then which checkers
ran and which were skipped, and why; the exit status is 1 when one fails.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import os
import subprocess
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

#: The environment variable naming a Python with nerfstudio (``--ns-python``'s default).
NS_PYTHON_ENV = "CONMAX3D_NS_PYTHON"

#: The camera models the original 3DGS loader accepts.
GS_CAMERAS = ("PINHOLE", "SIMPLE_PINHOLE")

#: A check's outcome: its details (OK), or a status and its details.
Outcome = str | tuple[str, str]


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


def gs_colmap(d: Path) -> Outcome:
    """``sparse/0`` as the original 3DGS loader reads it (the module docstring)."""
    import pycolmap
    from PIL import Image

    sparse = d / "sparse" / "0"
    if not any((sparse / f"points3D.{ext}").is_file() for ext in ("ply", "bin", "txt")):
        raise AssertionError("no points3D.ply, .bin or .txt to start the Gaussians from")
    rec = pycolmap.Reconstruction(str(sparse))
    problems = []
    for im in sorted(rec.images.values(), key=lambda im: im.name):
        path = d / "images" / Path(im.name).name  # the loader's os.path.basename(name)
        cam = rec.cameras[im.camera_id]
        if not path.is_file():
            problems.append(f"{im.name} is not in images/")
            continue
        with Image.open(path) as f:
            if f.size != (cam.width, cam.height):
                problems.append(
                    f"{im.name} is {f.size[0]}x{f.size[1]}, its camera {cam.width}x{cam.height}"
                )
    if problems:
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise AssertionError("; ".join(problems[:3]) + more)
    models = sorted({rec.cameras[im.camera_id].model.name for im in rec.images.values()})
    msg = (
        f"{len(rec.images)} images found by name in images/, each the size of its camera; "
        f"{rec.num_points3D()} points"
    )
    distorted = [m for m in models if m not in GS_CAMERAS]
    if distorted:
        return "NOTE", (
            f"camera model {', '.join(distorted)}: 3DGS needs undistorted PINHOLE/SIMPLE_PINHOLE "
            f"cameras (undistort the images first); {msg}"
        )
    return f"camera model {', '.join(models)}; {msg}"


#: ``(what the folder must hold, check name, the module it needs, the check)``, in the
#: order the lines print.
CHECKS: list[tuple[str, str, str, Callable[[Path], Outcome]]] = [
    ("transforms.json", "nerfstudio-data", "nerfstudio", ns_data),
    ("sparse/0", "pycolmap", "pycolmap", colmap_model),
    ("sparse/0", "3dgs", "pycolmap", gs_colmap),
    ("sparse/0", "nerfstudio colmap", "nerfstudio", ns_colmap),
    ("transforms.json+sparse/0", "nerfstudio colmap_to_json", "nerfstudio", ns_colmap_to_json),
    ("poses_bounds.npy", "llff", "conmax3d", llff),
]


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``conmax3d check`` (and of this file run as a script)."""
    ap.add_argument("folders", nargs="+", type=Path, metavar="DIR", help="output folders")
    ap.add_argument(
        "--ns-python",
        default=None,
        metavar="PATH",
        help=f"a Python with nerfstudio 1.1.5 (scripts/make_ns_venv.sh) to run the nerfstudio "
        f"checks in (default ${NS_PYTHON_ENV}; unset: this Python, if it has nerfstudio)",
    )
    ap.add_argument("--verbose", action="store_true", help="show the parsers' own output")
    ap.add_argument(
        "--only",
        choices=["nerfstudio"],
        default=None,
        help="run only the nerfstudio checks, in this Python, and print one JSON object per "
        "result (what the command runs in --ns-python)",
    )


def run(a: argparse.Namespace) -> int:
    """Run the checks of ``a`` (:func:`add_arguments`), print them; the exit status."""
    ns = [c for c in CHECKS if c[2] == "nerfstudio"]
    folders = [d for d in a.folders if d.is_dir()]
    results = [
        _result(d, "folder", "FAIL", "not a folder", "") for d in a.folders if d not in folders
    ]
    if a.only == "nerfstudio":
        results += _check_here(folders, ns, a.verbose)
    else:
        here = [c for c in CHECKS if c[2] != "nerfstudio"]
        python = a.ns_python or os.environ.get(NS_PYTHON_ENV)
        if python:
            results += _check_here(folders, here, a.verbose)
            results += _check_in(python, folders, ns, a.verbose)
        else:
            results += _check_here(folders, CHECKS, a.verbose)
        # both Pythons' results in the order they would have had in one
        folder = {str(d): n for n, d in enumerate(a.folders)}
        rank = {c[1]: n for n, c in enumerate(CHECKS)}
        results.sort(key=lambda r: (folder.get(r["folder"], 0), rank.get(r["check"], 0)))
    if a.only:
        for r in results:
            print(json.dumps(r))
    else:
        for r in results:
            if r["status"] != "NA":
                print(f"{r['status']:<4} {r['folder']} {r['check']}: {r['message']}")
        print(_checkers(results))
    return 1 if any(r["status"] == "FAIL" for r in results) else 0


def _result(d: Path | str, check: str, status: str, message: str, python: str) -> dict:
    return dict(folder=str(d), check=check, status=status, message=message, python=python)


def _check_here(folders: Sequence[Path], checks: list, verbose: bool) -> list[dict]:
    """Run ``checks`` in this Python; a check whose files a folder lacks is ``NA``."""
    out = []
    for d in folders:
        for entry, name, module, check in checks:
            if not all((d / e).exists() for e in entry.split("+")):
                out.append(_result(d, name, "NA", f"no {entry}", sys.executable))
                continue
            if importlib.util.find_spec(module) is None:
                why = f"{module} is not installed in {sys.executable}"
                out.append(_result(d, name, "SKIP", why, sys.executable))
                continue
            buf = io.StringIO()
            try:
                with contextlib.redirect_stdout(buf):
                    got = check(d)
                status, msg = got if isinstance(got, tuple) else ("OK", got)
            except ImportError as exc:  # e.g. pycolmap, to open a COLMAP input
                status, msg = "SKIP", f"{exc.name} is not installed in {sys.executable}"
            except Exception as exc:  # every failure is reported, the next check still runs
                status, msg = "FAIL", f"{type(exc).__name__}: {exc}"
                if verbose:
                    traceback.print_exc(file=sys.stderr)
            if verbose and buf.getvalue():
                print(buf.getvalue(), file=sys.stderr)
            out.append(_result(d, name, status, msg, sys.executable))
    return out


def _check_in(python: str, folders: Sequence[Path], checks: list, verbose: bool) -> list[dict]:
    """Run ``checks`` (the nerfstudio ones) in ``python``, this file run as a script."""
    if not Path(python).is_file():
        why = f"{python} (--ns-python or ${NS_PYTHON_ENV}) does not exist"
        return [_result(d, c[1], "SKIP", why, python) for d in folders for c in checks]
    cmd = [python, str(Path(__file__).resolve()), "--only", "nerfstudio"]
    cmd += [*(["--verbose"] if verbose else []), *map(str, folders)]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    results = []
    for line in proc.stdout.splitlines():
        with contextlib.suppress(ValueError):
            results.append(json.loads(line))
    if proc.returncode not in (0, 1) or not results:
        why = f"{python} exited with status {proc.returncode} (its error is above)"
        return [_result(d, c[1], "FAIL", why, python) for d in folders for c in checks]
    return results


def _checkers(results: list[dict]) -> str:
    """Which checkers ran, in which Python, and which were skipped, and why."""
    ran: dict[str, list[str]] = {}
    skipped: dict[str, list[str]] = {}
    for r in (r for r in results if r["status"] != "NA"):
        if r["check"] == "folder":
            continue
        into, key = (skipped, r["message"]) if r["status"] == "SKIP" else (ran, r["python"])
        if r["check"] not in into.setdefault(key, []):
            into[key].append(r["check"])
    done = {c for checks in ran.values() for c in checks}
    lines = [f"checkers run in {py}: {', '.join(checks)}" for py, checks in ran.items()]
    for why, checks in skipped.items():
        if rest := [c for c in checks if c not in done]:
            lines.append(f"checkers skipped: {', '.join(rest)}: {why}")
    if any("nerfstudio is not installed" in why for why in skipped):
        lines.append(
            f"  (give --ns-python PATH or set {NS_PYTHON_ENV} to a Python with nerfstudio; "
            "scripts/make_ns_venv.sh builds one)"
        )
    seen = done | {c for checks in skipped.values() for c in checks}
    if absent := [c[1] for c in CHECKS if c[1] not in seen]:
        lines.append(f"checkers not run (no folder holds what they read): {', '.join(absent)}")
    return "\n".join(lines or ["no checker ran"])


if __name__ == "__main__":
    # Run as a script (in the nerfstudio venv): this folder's modules are not top-level ones.
    here = Path(__file__).resolve().parent
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
