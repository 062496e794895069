"""The bad-input corpus: every awkward input we know of through ``conmax3d select``.

Each case builds its input at test time (small), runs the CLI in-process and checks the
contract of the CLI with bad input:

* the exit code (0 when the input is usable after skipping, 1 bad input, 2 bad parameter);
* a failure prints exactly one ``conmax3d: error:`` line, containing the expected text, and
  never the generic ``error: SomeError: ...`` of an unhandled exception;
* no traceback is printed;
* the input is untouched (hash of every file's bytes, mode and mtime, before and after);
* no partial output is left: a failed run leaves no ``--out`` (or the earlier one as it
  was) and no temporary folder beside it; a successful run's images all decode.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conmax3d.cli import main
from tests.conftest import _tree_digest
from tests.pipeline.test_cli_bad_inputs import write_images
from tests.sources.test_sources_video import write_video

#: The generic one-liner of an unhandled exception (a bug, not a message for the user).
UNHANDLED = re.compile(r"error: [A-Za-z_.]*(Error|Exception|Interrupt)\b.*: ")


@dataclass
class Case:
    """One corpus entry: what to run, what must come out."""

    args: list[str]
    rc: int
    message: str | None = None  # text of the error line (rc != 0), or of a warning (rc 0)
    inputs: list[Path] = field(default_factory=list)
    out: Path | None = None
    cwd: Path | None = None
    before: Callable[[], None] | None = None  # run before the checked command
    absent: str | None = None  # text that must not be printed


CASES: dict[str, Callable[[Path], Case]] = {}


def case(fn: Callable[[Path], Case]) -> Callable[[Path], Case]:
    CASES[fn.__name__] = fn
    return fn


def select_args(inp: Path | str, out: Path | str, *extra: str, k: int = 2) -> list[str]:
    method = [] if "--method" in extra else ["--method", "uniform"]
    return ["select", str(inp), "-k", str(k), "--out", str(out), *method, "--no-report", *extra]


def images_case(
    tmp: Path, bad: dict[str, bytes], rc: int = 0, message: str | None = None, *extra: str
) -> Case:
    inp = tmp / "in"
    write_images(inp, 4)
    for name, data in bad.items():
        (inp / name).write_bytes(data)
    return Case(select_args(inp, tmp / "out", *extra), rc, message, [inp], tmp / "out")


def png_bytes(size: tuple[int, int] = (96, 64), seed: int = 5) -> bytes:
    import io

    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    Image.fromarray((rng.random((size[1], size[0], 3)) * 255).astype(np.uint8)).save(buf, "PNG")
    return buf.getvalue()


def jpeg_bytes(size: tuple[int, int] = (96, 64), seed: int = 6) -> bytes:
    import io

    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    arr = (rng.random((size[1], size[0], 3)) * 255).astype(np.uint8)
    Image.fromarray(arr).save(buf, "JPEG", quality=90)
    return buf.getvalue()


def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_claiming(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width x height`` (a decompression bomb by size)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def jpeg_with_bad_exif() -> bytes:
    """A JPEG whose EXIF tags point past the end of the data (Pillow warns "Corrupt EXIF")."""
    import io

    tiff = b"MM\x00\x2a\x00\x00\x00\x08" + struct.pack(">H", 2)
    tiff += struct.pack(">HHII", 0x010F, 2, 64, 0x00FFFFFF) + struct.pack(">HHHH", 0x0112, 3, 1, 0)
    arr = (np.random.default_rng(0).random((64, 96, 3)) * 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, "JPEG", exif=b"Exif\x00\x00" + tiff + b"\0\0\0\0")
    return buf.getvalue()


def corrupt_idat(seed: int = 0) -> bytes:
    """A PNG whose image data is damaged but whose chunk CRCs still match."""
    data = bytearray(png_bytes())
    at = data.index(b"IDAT")
    n = struct.unpack(">I", data[at - 4 : at])[0]
    body = bytearray(data[at + 4 : at + 4 + n])
    rng = np.random.default_rng(seed)
    for i in rng.integers(len(body) // 2, len(body), 24):
        body[i] ^= 0xFF
    return bytes(data[: at - 4]) + chunk(b"IDAT", bytes(body)) + bytes(data[at + 8 + n :])


# --- output (item 1, 4, 7)


@case
def overwrite_onto_folder_holding_the_images(tmp: Path) -> Case:
    proj = tmp / "proj"
    write_images(proj / "images", 4)
    (proj / "notes.txt").write_text("precious")
    return Case(select_args(proj / "images", proj, "--overwrite"), 1, "contains the input", [proj])


@case
def overwrite_onto_folder_holding_the_video(tmp: Path) -> Case:
    work = tmp / "work"
    work.mkdir()
    clip = write_video(work / "clip.mp4", n=12)
    (work / "work").mkdir()
    return Case(select_args(clip, work, "--overwrite"), 1, "contains the input", [work])


@case
def overwrite_onto_a_user_folder(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "out").mkdir()
    (tmp / "out" / "thesis.tex").write_text("precious")
    args = select_args(tmp / "in", tmp / "out", "--overwrite")
    return Case(args, 1, "not a previous conmax3d output", [tmp / "in", tmp / "out"])


@case
def output_inside_the_input(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    return Case(select_args(tmp / "in", tmp / "in" / "sel"), 1, "inside the input", [tmp / "in"])


@case
def output_is_the_input(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    args = select_args(tmp / "in", tmp / "in", "--overwrite")
    return Case(args, 1, "inside the input", [tmp / "in"])


@case
def output_is_a_file(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "o.txt").write_text("x")
    return Case(
        select_args(tmp / "in", tmp / "o.txt"), 1, "not a folder", [tmp / "in", tmp / "o.txt"]
    )


@case
def output_not_empty(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "out").mkdir()
    (tmp / "out" / "a").write_text("a")
    return Case(
        select_args(tmp / "in", tmp / "out"), 1, "use --overwrite", [tmp / "in", tmp / "out"]
    )


@case
def output_under_proc(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    return Case(select_args(tmp / "in", "/proc/conmax3d-x"), 1, "cannot write output", [tmp / "in"])


@case
def output_under_a_file(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "f").write_text("x")
    args = select_args(tmp / "in", tmp / "f" / "sub")
    return Case(args, 1, "cannot create output folder", [tmp / "in", tmp / "f"])


@case
def output_is_the_current_folder(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "w").mkdir()
    (tmp / "w" / "x").write_text("x")
    args = select_args(tmp / "in", ".", "--overwrite")
    return Case(args, 1, "current folder", [tmp / "in", tmp / "w"], cwd=tmp / "w")


@case
def video_output_beside_the_video(tmp: Path) -> Case:
    d = tmp / "dir"
    d.mkdir()
    write_video(d / "Beer.mp4", n=12)
    args = select_args("Beer.mp4", "runs/beer")
    return Case(args, 0, None, [d / "Beer.mp4"], d / "runs" / "beer", cwd=d)


# --- frames (items 2, 3, 11)


@case
def truncated_png_default_method(tmp: Path) -> Case:
    bad = {"IMG_9.png": png_bytes()[:300]}
    return images_case(tmp, bad, 0, "IMG_9.png", "--method", "conmax3d", "--embedder", "color")


@case
def corrupt_png_data_uniform(tmp: Path) -> Case:
    return images_case(tmp, {"IMG_9.png": corrupt_idat()}, 0, "IMG_9.png")


@case
def corrupt_png_data_default_method(tmp: Path) -> Case:
    extra = ("--method", "conmax3d", "--embedder", "color")
    return images_case(tmp, {"IMG_9.png": corrupt_idat(1)}, 0, "IMG_9.png", *extra)


@case
def decompression_bomb(tmp: Path) -> Case:
    return images_case(tmp, {"IMG_9.png": png_claiming(20000, 10000)}, 0, "too large")


@case
def jpeg_with_corrupt_exif(tmp: Path) -> Case:
    c = images_case(tmp, {"IMG_9.jpg": jpeg_with_bad_exif()}, 0, None)
    c.absent = "EXIF"  # Pillow's warning goes to the debug log, not to stderr
    return c


@case
def empty_png(tmp: Path) -> Case:
    return images_case(tmp, {"IMG_9.png": b""}, 0, "IMG_9.png")


@case
def text_named_jpg(tmp: Path) -> Case:
    return images_case(tmp, {"IMG_9.jpg": b"not an image at all"}, 0, "IMG_9.jpg")


@case
def truncated_jpeg(tmp: Path) -> Case:
    return images_case(tmp, {"IMG_9.jpg": jpeg_bytes()[:700]}, 0, "IMG_9.jpg")


@case
def dangling_symlink(tmp: Path) -> Case:
    c = images_case(tmp, {})
    (tmp / "in" / "IMG_9.png").symlink_to(tmp / "gone.png")
    c.message = "dangling"
    return c


@case
def only_unreadable_images(tmp: Path) -> Case:
    inp = tmp / "in"
    inp.mkdir()
    for i in range(3):
        (inp / f"x{i}.png").write_bytes(png_bytes()[: 100 + i])
    return Case(select_args(inp, tmp / "out"), 1, "can be decoded", [inp])


@case
def too_few_after_skipping(tmp: Path) -> Case:
    c = images_case(tmp, {"IMG_9.png": b"junk"}, 1, "fewer than k=5")
    c.args[c.args.index("-k") + 1] = "5"
    return c


@case
def empty_folder(tmp: Path) -> Case:
    (tmp / "in").mkdir()
    return Case(select_args(tmp / "in", tmp / "out"), 1, "contains no image files", [tmp / "in"])


@case
def missing_input(tmp: Path) -> Case:
    return Case(select_args(tmp / "nope", tmp / "out"), 1, "does not exist")


@case
def text_file_input(tmp: Path) -> Case:
    (tmp / "notes.txt").write_text("hello")
    args = select_args(tmp / "notes.txt", tmp / "out")
    return Case(args, 1, "not a folder of images or a video", [tmp / "notes.txt"])


# --- parameters (item 4)


@case
def fps_infinite(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    return Case(select_args(clip, tmp / "out", "--fps", "inf"), 2, "invalid fps=inf", [clip])


@case
def fps_nan(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    return Case(select_args(clip, tmp / "out", "--fps", "nan"), 2, "invalid fps=nan", [clip])


@case
def fps_zero(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    return Case(select_args(clip, tmp / "out", "--fps", "0"), 2, "invalid fps=0", [clip])


@case
def fps_and_every(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    args = select_args(clip, tmp / "out", "--fps", "2", "--every", "2")
    return Case(args, 2, "at most one of them", [clip])


@case
def fps_on_images(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    args = select_args(tmp / "in", tmp / "out", "--fps", "2")
    return Case(args, 2, "only applies to video", [tmp / "in"])


@case
def k_zero(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    return Case(select_args(tmp / "in", tmp / "out", k=0), 2, "invalid k=0", [tmp / "in"])


@case
def long_side_too_small(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    args = select_args(tmp / "in", tmp / "out", "--long-side", "8")
    return Case(args, 2, "invalid long_side=8", [tmp / "in"])


@case
def unknown_method(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    args = select_args(tmp / "in", tmp / "out", "--method", "nosuch")
    return Case(args, 2, "nosuch", [tmp / "in"])


@case
def downscale_on_images(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    args = select_args(tmp / "in", tmp / "out", "--downscale", "2")
    return Case(args, 2, "only applies to LLFF and COLMAP", [tmp / "in"])


# --- video (items 4, 6)


@case
def video_that_is_text(tmp: Path) -> Case:
    (tmp / "clip.mp4").write_text("not a video")
    args = select_args(tmp / "clip.mp4", tmp / "out")
    return Case(args, 1, "cannot be opened as a video", [tmp / "clip.mp4"])


@case
def truncated_video_mkv(tmp: Path) -> Case:
    clip = write_video(tmp / "full.mkv", n=40)
    data = clip.read_bytes()
    (tmp / "cut.mkv").write_bytes(data[: len(data) * 2 // 3])
    clip.unlink()
    return Case(select_args(tmp / "cut.mkv", tmp / "out"), 0, None, [tmp / "cut.mkv"], tmp / "out")


@case
def truncated_video_mp4(tmp: Path) -> Case:
    # An mp4's index (moov) is written last: cut off, nothing describes the stream.
    clip = write_video(tmp / "full.mp4", n=40)
    data = clip.read_bytes()
    (tmp / "cut.mp4").write_bytes(data[: len(data) * 2 // 3])
    clip.unlink()
    return Case(select_args(tmp / "cut.mp4", tmp / "out"), 1, "no video stream", [tmp / "cut.mp4"])


@case
def video_cache_is_a_file(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    (tmp / "cachefile").write_text("x")
    args = select_args(clip, tmp / "out", "--cache", str(tmp / "cachefile"))
    return Case(args, 1, "cannot use the cache folder", [clip, tmp / "cachefile"])


@case
def image_cache_is_a_file(tmp: Path) -> Case:
    write_images(tmp / "in", 3)
    (tmp / "cachefile").write_text("x")
    extra = ("--method", "conmax3d", "--embedder", "color", "--cache", str(tmp / "cachefile"))
    args = select_args(tmp / "in", tmp / "out", *extra)
    return Case(
        args, 1, "is not a folder: give a folder as --cache", [tmp / "in", tmp / "cachefile"]
    )


@case
def damaged_extracted_video_frame(tmp: Path) -> Case:
    clip = write_video(tmp / "clip.mp4", n=12)
    cache = tmp / "cache"
    args = [*select_args(clip, tmp / "out", "--cache", str(cache))]

    def damage() -> None:
        assert main(["--quiet", *select_args(clip, tmp / "first", "--cache", str(cache))]) == 0
        for f in sorted((cache / "video").rglob("frame_*.png"))[:1]:
            f.write_bytes(f.read_bytes()[:200])

    extra = ("--method", "conmax3d", "--embedder", "color")
    return Case([*args, *extra], 0, "damaged", [clip], tmp / "out", before=damage)


# --- cache (item 6)


@case
def cache_entry_with_wrong_arrays(tmp: Path) -> Case:
    write_images(tmp / "in", 4)
    cache = tmp / "cache"
    # One worker: the warning is logged where this test captures stderr (a forked worker
    # writes to the process's own stderr, which redirect_stderr does not reach).
    extra = ("--method", "conmax3d", "--embedder", "color", "--cache", str(cache), "--workers", "1")

    def poison() -> None:
        assert main(["--quiet", *select_args(tmp / "in", tmp / "first", *extra)]) == 0
        # The assembled table would serve the rerun without reading the frame entries.
        shutil.rmtree(cache / "segment_table")
        for f in (cache / "embeddings").glob("*.npz"):
            # Lists an array it does not hold (an entry without a list is an older layout's,
            # recomputed without a warning).
            np.savez(f, other=np.zeros(3), __conmax3d_fields__=np.array(["embeddings"]))

    args = select_args(tmp / "in", tmp / "out", *extra)
    return Case(args, 0, "recomputing", [tmp / "in"], tmp / "out", before=poison)


@case
def cache_entry_not_a_zip(tmp: Path) -> Case:
    write_images(tmp / "in", 4)
    cache = tmp / "cache"
    # One worker: the warning is logged where this test captures stderr (a forked worker
    # writes to the process's own stderr, which redirect_stderr does not reach).
    extra = ("--method", "conmax3d", "--embedder", "color", "--cache", str(cache), "--workers", "1")

    def poison() -> None:
        assert main(["--quiet", *select_args(tmp / "in", tmp / "first", *extra)]) == 0
        shutil.rmtree(cache / "segment_table")
        for f in (cache / "masks").glob("*.npz"):
            f.write_bytes(b"garbage")

    args = select_args(tmp / "in", tmp / "out", *extra)
    return Case(args, 0, "recomputing", [tmp / "in"], tmp / "out", before=poison)


# --- LLFF (item 4)


def llff_scene(tmp: Path, edit: Callable[[np.ndarray], np.ndarray] | None = None) -> Path:
    root = tmp / "llff"
    write_images(root / "images", 5)
    rows = np.zeros((5, 17))
    for i in range(5):
        pose = np.concatenate([np.eye(3), [[i * 0.1], [0.0], [0.0]], [[64], [96], [80.0]]], 1)
        rows[i, :15] = pose.reshape(-1)
        rows[i, 15:] = (0.5, 10.0)
    np.save(root / "poses_bounds.npy", edit(rows) if edit else rows)
    return root


def _set(col: int, value: float) -> Callable[[np.ndarray], np.ndarray]:
    def edit(rows: np.ndarray) -> np.ndarray:
        rows[2, col] = value
        return rows

    return edit


@case
def llff_good(tmp: Path) -> Case:
    root = llff_scene(tmp)
    return Case(select_args(root, tmp / "out"), 0, None, [root], tmp / "out")


@case
def llff_height_zero(tmp: Path) -> Case:
    root = llff_scene(tmp, _set(4, 0.0))
    return Case(select_args(root, tmp / "out"), 1, "height, width or focal length", [root])


@case
def llff_width_zero(tmp: Path) -> Case:
    root = llff_scene(tmp, _set(9, 0.0))
    return Case(select_args(root, tmp / "out"), 1, "height, width or focal length", [root])


@case
def llff_focal_zero(tmp: Path) -> Case:
    root = llff_scene(tmp, _set(14, 0.0))
    return Case(select_args(root, tmp / "out"), 1, "height, width or focal length", [root])


@case
def llff_nan(tmp: Path) -> Case:
    root = llff_scene(tmp, _set(3, float("nan")))
    return Case(select_args(root, tmp / "out"), 1, "non-finite", [root])


@case
def llff_wrong_shape(tmp: Path) -> Case:
    root = llff_scene(tmp, lambda r: r[:, :12])
    return Case(select_args(root, tmp / "out"), 1, "expected (N, 17)", [root])


@case
def llff_row_count_mismatch(tmp: Path) -> Case:
    root = llff_scene(tmp, lambda r: r[:4])
    return Case(select_args(root, tmp / "out"), 1, "has 4 rows", [root])


@case
def llff_not_npy(tmp: Path) -> Case:
    root = llff_scene(tmp)
    (root / "poses_bounds.npy").write_bytes(b"garbage")
    return Case(select_args(root, tmp / "out"), 1, "cannot be read", [root])


# --- COLMAP (item 4)


def colmap_scene(tmp: Path, truncate: str | None = None) -> Path:
    import pycolmap

    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs, opts.num_cameras_per_rig, opts.num_frames_per_rig = 1, 1, 5
    opts.num_points3D, opts.camera_width, opts.camera_height = 40, 96, 64
    rec = pycolmap.synthesize_dataset(opts)
    root = tmp / "colmap"
    model = root / "sparse" / "0"
    model.mkdir(parents=True)
    rec.write(str(model))
    (root / "images").mkdir()
    for i, im in enumerate(rec.images.values()):
        (root / "images" / im.name).write_bytes(png_bytes(seed=i))
    if truncate:
        f = model / truncate
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    return root


@case
def colmap_good(tmp: Path) -> Case:
    root = colmap_scene(tmp)
    return Case(select_args(root, tmp / "out"), 0, None, [root], tmp / "out")


@case
def colmap_truncated_images_bin(tmp: Path) -> Case:
    root = colmap_scene(tmp, "images.bin")
    return Case(select_args(root, tmp / "out"), 1, "not a readable COLMAP model", [root])


@case
def colmap_truncated_points3d_bin(tmp: Path) -> Case:
    root = colmap_scene(tmp, "points3D.bin")
    return Case(select_args(root, tmp / "out"), 1, "not a readable COLMAP model", [root])


@case
def colmap_truncated_points3d_bin_pcm(tmp: Path) -> Case:
    root = colmap_scene(tmp, "points3D.bin")
    args = select_args(root, tmp / "out", "--method", "pcm")
    return Case(args, 1, "points3D.bin is truncated", [root])


@case
def colmap_truncated_cameras_bin(tmp: Path) -> Case:
    root = colmap_scene(tmp, "cameras.bin")
    return Case(select_args(root, tmp / "out"), 1, "not a readable COLMAP model", [root])


# --- nerfstudio (4, 5, 13)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ns_scene(
    tmp: Path,
    *,
    top: dict | None = None,
    frame: Callable[[int, dict], dict] | None = None,
    text: str | None = None,
    scale: float = 1.0,
) -> Path:
    root = tmp / "ns"
    write_images(root / "images", 5)
    frames = []
    for i in range(5):
        m = np.eye(4)
        m[:3, :3] = scale * rot_z(0.2 * i)
        m[:3, 3] = (np.cos(0.2 * i), np.sin(0.2 * i), 0.5)
        f = {"file_path": f"images/IMG_{i}.png", "transform_matrix": m.tolist()}
        frames.append(frame(i, f) if frame else f)
    doc = {"fl_x": 80.0, "w": 96, "h": 64, **(top or {}), "frames": frames}
    (root / "transforms.json").write_text(text if text is not None else json.dumps(doc))
    return root


def ns_case(tmp: Path, rc: int, message: str | None, **kw) -> Case:
    root = ns_scene(tmp, **kw)
    out = tmp / "out"
    return Case(select_args(root, out), rc, message, [root], out if rc == 0 else None)


@case
def ns_good(tmp: Path) -> Case:
    return ns_case(tmp, 0, None)


@case
def ns_invalid_json(tmp: Path) -> Case:
    return ns_case(tmp, 1, "is not valid JSON (line 2, column", text='{"frames": [\n  ,]}')


@case
def ns_json_list(tmp: Path) -> Case:
    return ns_case(tmp, 1, "holds a JSON list", text="[1, 2, 3]")


@case
def ns_no_frames(tmp: Path) -> Case:
    return ns_case(tmp, 1, "has no 'frames' list", text='{"fl_x": 3}')


@case
def ns_camera_angle_zero(tmp: Path) -> Case:
    top = {"fl_x": None, "camera_angle_x": 0}
    return ns_case(tmp, 1, "camera_angle_x=0 is not a number in (0, 3.14159)", top=top)


@case
def ns_focal_string(tmp: Path) -> Case:
    return ns_case(tmp, 1, "fl_x='wide' is not a positive number", top={"fl_x": "wide"})


@case
def ns_focal_negative(tmp: Path) -> Case:
    return ns_case(tmp, 1, "fl_x=-5 is not a positive number", top={"fl_x": -5})


@case
def ns_no_focal(tmp: Path) -> Case:
    return ns_case(tmp, 1, "no focal length", top={"fl_x": None})


@case
def ns_file_path_null(tmp: Path) -> Case:
    def frame(i: int, f: dict) -> dict:
        return {**f, "file_path": None} if i == 3 else f

    return ns_case(tmp, 0, "have no file_path string", frame=frame)


@case
def ns_missing_transform_matrix(tmp: Path) -> Case:
    def frame(i: int, f: dict) -> dict:
        return {"file_path": f["file_path"]} if i == 1 else f

    return ns_case(tmp, 1, "has no valid transform_matrix", frame=frame)


@case
def ns_transform_matrix_string(tmp: Path) -> Case:
    def frame(i: int, f: dict) -> dict:
        return {**f, "transform_matrix": "eye"} if i == 1 else f

    return ns_case(tmp, 1, "transform_matrix", frame=frame)


@case
def ns_scaled_rotations(tmp: Path) -> Case:
    return ns_case(tmp, 0, "rotations are scaled by 0.21", scale=0.21)


@case
def ns_sheared_rotation(tmp: Path) -> Case:
    def frame(i: int, f: dict) -> dict:
        if i == 2:
            m = np.asarray(f["transform_matrix"])
            m[0, 1] += 0.3
            return {**f, "transform_matrix": m.tolist()}
        return f

    return ns_case(tmp, 1, "IMG_2.png: transform_matrix rotation is not orthonormal", frame=frame)


@case
def ns_mirrored_rotation(tmp: Path) -> Case:
    def frame(i: int, f: dict) -> dict:
        if i == 4:
            m = np.asarray(f["transform_matrix"])
            m[:3, 2] *= -1
            return {**f, "transform_matrix": m.tolist()}
        return f

    return ns_case(tmp, 1, "IMG_4.png: transform_matrix rotation has determinant", frame=frame)


@case
def ns_images_missing(tmp: Path) -> Case:
    root = ns_scene(tmp)
    for p in (root / "images").iterdir():
        p.unlink()
    return Case(select_args(root, tmp / "out"), 1, "do not exist", [root])


# --- the runner


def _hidden_leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".") and "tmp" in p.name]


def run_case(tmp: Path, name: str) -> tuple[int, str]:
    """Build and run corpus case ``name``, asserting the contract; return (rc, stderr)."""
    import contextlib
    import io

    c = CASES[name](tmp)
    digests = {p: _tree_digest(p) for p in c.inputs}
    out_before = _tree_digest(c.out) if c.out is not None and c.out.exists() else None
    old = Path.cwd()
    err = io.StringIO()
    try:
        if c.cwd is not None:
            os.chdir(c.cwd)
        if c.before is not None:
            c.before()
        # Python warnings reach stderr in a real run; pytest would capture them instead.
        with (
            contextlib.redirect_stderr(err),
            contextlib.redirect_stdout(io.StringIO()),
            warnings.catch_warnings(record=True) as caught,
        ):
            warnings.simplefilter("always")
            rc = main(["--quiet", *c.args])
    finally:
        os.chdir(old)
    shown = [w for w in caught if not issubclass(w.category, ResourceWarning)]
    text = err.getvalue() + "".join(f"{w.category.__name__}: {w.message}\n" for w in shown)
    assert rc == c.rc, f"{name}: exit {rc}, expected {c.rc}: {text}"
    assert "Traceback" not in text, f"{name}: traceback printed: {text}"
    assert not UNHANDLED.search(text), f"{name}: unhandled exception: {text}"
    assert c.absent is None or c.absent not in text, f"{name}: {c.absent!r} printed: {text}"
    errors = [ln for ln in text.splitlines() if ln.startswith("conmax3d: error:")]
    if rc != 0:
        assert len(errors) == 1, f"{name}: expected one error line: {text}"
        assert c.message is None or c.message in errors[0], f"{name}: {errors[0]}"
    else:
        assert not errors, f"{name}: {text}"
        assert c.message is None or c.message in text, f"{name}: no {c.message!r} in {text}"
        assert c.out is not None and (c.out / "selection.json").is_file()
        for img in (c.out / "images").iterdir():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the corrupt-EXIF case's copy warns again
                with Image.open(img) as im:
                    im.load()  # an output never holds a frame that does not decode
    for p, d in digests.items():
        assert _tree_digest(p) == d, f"{name}: the input {p} was changed"
    out = c.out
    if rc != 0 and out is not None:
        if out_before is None:
            assert not out.exists(), f"{name}: partial output left in {out}"
        else:
            assert _tree_digest(out) == out_before, f"{name}: the earlier output changed"
    arg_out = Path(c.args[c.args.index("--out") + 1])
    arg_out = arg_out if arg_out.is_absolute() else (c.cwd or Path.cwd()) / arg_out
    parent = arg_out.parent
    if parent.is_dir() and str(parent).startswith(str(tmp)):
        assert not _hidden_leftovers(parent), f"{name}: temporary folders left in {parent}"
    return rc, text


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_corpus(tmp_path, name):
    run_case(tmp_path, name)


def test_pcm_warning_is_printed_once(tmp_path, capsys):
    # The synthetic model's points have no observations: pcm fills every pick and warns.
    root = colmap_scene(tmp_path)
    args = select_args(root, tmp_path / "out", "--method", "pcm", k=3)
    assert main(["--quiet", *args]) == 0
    err = capsys.readouterr().err
    assert err.count("pcm: no frame adds new 3D points") == 1, err
