"""Which frames see which 3D points: read from a COLMAP model, or reconstructed with pycolmap.

PCM (the point-cloud-maximisation baseline) needs, for every frame, the set of 3D points it
observes. This module provides it from, in order of preference:

1. A complete COLMAP model of the input (``cameras``, ``images`` and ``points3D`` files):
   the point tracks say which images see which points. Model images are matched to frames
   by file name (the record's source file name, then its decoded file name, then its output
   name); frames the model does not contain are *unregistered*.
2. Sparse SfM with pycolmap on the frames themselves: the frames are written at a working
   resolution into a workspace, SIFT features are extracted (CPU unless pycolmap has CUDA),
   matched exhaustively up to ``exhaustive_max`` frames and sequentially beyond, and
   incrementally mapped. The largest reconstruction is kept; frames outside it are
   unregistered. The workspace is keyed by the frames' content hashes and the parameters,
   and reused when a finished one (``done.json``) exists.
3. Optionally, dense points (patch-match stereo and fusion, CUDA only): each fused point is
   seen by the images that ``fused.ply.vis`` lists.

COLMAP's random choices are seeded (:attr:`SfMOptions.seed`), but multi-threaded matching
and verification are not bit-for-bit reproducible (two fresh fern runs: 1,845 and 1,844
points, the same PCM picks); the reused workspace makes later runs identical.
"""

from __future__ import annotations

import json
import logging
import shutil
import struct
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from conmax3d.cache import key_digest
from conmax3d.progress import ProgressCallback, no_progress, track
from conmax3d.sources.colmap_model import quiet_colmap, read_model

if TYPE_CHECKING:
    from conmax3d.sources.base import FrameSet

log = logging.getLogger(__name__)

#: Bumped when the workspace layout or the SfM recipe changes, so old workspaces are not reused.
SFM_VERSION = 2


@dataclass
class Visibility:
    """3D points seen by each frame of a frame set.

    Attributes:
        points: ``points[i]``: sorted unique ids (``int64`` in ``[0, n_points)``) of the
            points frame ``i`` sees; empty for unregistered frames.
        n_points: Number of distinct points.
        registered: ``(N,)`` whether the frame is part of the model.
        source: ``"colmap"`` (the input's model), ``"sfm"`` (pycolmap sparse) or ``"dense"``.
        model_dir: The COLMAP model the points come from.
        info: Extras for stats (``cached``, ``n_models``, ``unmatched_model_images``...).
    """

    points: list[np.ndarray]
    n_points: int
    registered: np.ndarray
    source: str
    model_dir: Path | None = None
    info: dict[str, Any] = field(default_factory=dict)


def has_complete_model(model_dir: Path | None) -> bool:
    """Whether ``model_dir`` holds cameras, images and points3D (binary or text)."""
    if model_dir is None or not Path(model_dir).is_dir():
        return False
    d = Path(model_dir)
    return all(
        (d / f"{stem}.bin").is_file() or (d / f"{stem}.txt").is_file()
        for stem in ("cameras", "images", "points3D")
    )


def _frame_lookup(frames: FrameSet) -> dict[str, int]:
    """Name -> frame index, from every kind of name that is unique across the frames.

    Source file names take precedence over decoded-file and output names; a kind of name
    shared by several frames (video frames all have the video as source) is not used.
    """
    lookup: dict[str, int] = {}
    for attr in ("name", "path", "source_path"):  # later assignments win
        names = [Path(getattr(r, attr)).name for r in frames.records]
        if len(set(names)) == len(names):
            lookup.update((name, i) for i, name in enumerate(names))
    return lookup


def visibility_from_reconstruction(
    rec: Any,
    n_frames: int,
    image_to_frame: dict[int, int],
    source: str,
    model_dir: Path | None = None,
) -> Visibility:
    """Visibility from a ``pycolmap.Reconstruction`` whose images map to frames.

    Args:
        rec: The reconstruction.
        n_frames: Number of frames.
        image_to_frame: Model image id -> frame index (images not in it are ignored).
        source: Recorded in :attr:`Visibility.source`.
        model_dir: Recorded in :attr:`Visibility.model_dir`.
    """
    raw: list[list[int]] = [[] for _ in range(n_frames)]
    registered = np.zeros(n_frames, dtype=bool)
    for image_id, frame in image_to_frame.items():
        image = rec.images[image_id]
        if not image.has_pose:
            continue
        registered[frame] = True
        raw[frame].extend(int(p.point3D_id) for p in image.get_observation_points2D())
    return _compact(raw, registered, source, model_dir)


def _compact(
    raw: list[list[int]], registered: np.ndarray, source: str, model_dir: Path | None
) -> Visibility:
    arrays = [np.unique(np.asarray(r, dtype=np.int64)) for r in raw]
    universe = np.unique(np.concatenate(arrays)) if arrays else np.zeros(0, np.int64)
    points = [np.searchsorted(universe, a).astype(np.int64) for a in arrays]
    return Visibility(points, int(universe.size), registered, source, model_dir)


def read_model_visibility(model_dir: Path, frames: FrameSet) -> Visibility:
    """Visibility from a COLMAP model describing (some of) ``frames``.

    Model images are matched to frames by file name (see the module docstring); model images
    that match no frame are counted in ``info["unmatched_model_images"]``.
    """

    rec = read_model(Path(model_dir))
    lookup = _frame_lookup(frames)
    mapping: dict[int, int] = {}
    unmatched = 0
    for image_id, image in rec.images.items():
        frame = lookup.get(image.name, lookup.get(Path(image.name).name))
        if frame is None:
            unmatched += 1
        else:
            mapping[int(image_id)] = frame
    vis = visibility_from_reconstruction(rec, len(frames), mapping, "colmap", Path(model_dir))
    vis.info["unmatched_model_images"] = unmatched
    return vis


# COLMAP's glog lines show only with --debug (one rule, in the COLMAP source).
_quiet_colmap = quiet_colmap


@dataclass(frozen=True)
class SfMOptions:
    """How the frames are reconstructed (part of the workspace key).

    Attributes:
        max_side: Long side, in pixels, of the images SfM sees (frames larger than this are
            downscaled; smaller ones are used as they are).
        single_camera: One shared SIMPLE_RADIAL camera for all frames (video, LLFF); else
            one camera per image.
        exhaustive_max: Match every pair up to this many frames, sequentially beyond.
        seq_overlap: Neighbours matched per frame by sequential matching.
        seed: Seed of COLMAP's RANSAC and initialisation.
        vocab_tree: A COLMAP vocabulary-tree file: sequential matching then also matches
            each frame with its visually nearest frames (loop closure). "" (default): no
            loop detection (pycolmap would download a tree, and there may be no network).
    """

    max_side: int = 504
    single_camera: bool = True
    exhaustive_max: int = 100
    seq_overlap: int = 10
    seed: int = 0
    vocab_tree: str = ""


#: Options added after workspaces were first keyed: part of the key only when set, so
#: that workspaces made before they existed are still reused.
_LATER_OPTIONS = {"vocab_tree": ""}


def sfm_workspace_key(frames: FrameSet, opts: SfMOptions) -> str:
    """Digest of the frames' content hashes (in order) and the SfM options."""
    hashes = [frames.content_hash(i) for i in range(len(frames))]
    keyed = {k: v for k, v in opts.__dict__.items() if _LATER_OPTIONS.get(k, object()) != v}
    return key_digest({"v": SFM_VERSION, "frames": hashes, "opts": keyed})


def reuse_workspace(workspace: Path, version: int) -> dict[str, Any] | None:
    """The ``done.json`` of a finished run of ``version`` in ``workspace`` (with
    ``cached=True``), or None after removing whatever an unfinished or outdated run left."""
    done = workspace / "done.json"
    if done.is_file():
        try:
            info: dict[str, Any] = json.loads(done.read_text())
            if info.get("v") == version:
                info["cached"] = True
                return info
        except (OSError, ValueError):
            pass
    if workspace.exists():
        shutil.rmtree(workspace)
    return None


def match_features(
    db: Path, matcher: str, seed: int, seq_overlap: int, vocab_tree: str | None = None
) -> None:
    """Match the features of ``db``: every pair (``"exhaustive"``) or each image with its
    ``seq_overlap`` successors (``"sequential"``, with loop closure when a vocabulary tree
    is given); two-view verification seeded by ``seed``."""
    import pycolmap

    verify = pycolmap.TwoViewGeometryOptions()
    verify.ransac.random_seed = seed  # the default (-1) seeds from the clock
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(db, verification_options=verify)
        return
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = seq_overlap
    if vocab_tree:
        pairing.loop_detection = True
        pairing.vocab_tree_path = vocab_tree
    pycolmap.match_sequential(db, pairing_options=pairing, verification_options=verify)


def _image_names(n: int) -> list[str]:
    return [f"frame_{i:05d}.png" for i in range(n)]


def _write_images(
    frames: FrameSet, image_dir: Path, max_side: int, progress: ProgressCallback
) -> None:
    from PIL import Image

    image_dir.mkdir(parents=True, exist_ok=True)
    w, h = frames.size
    scale = min(1.0, max_side / max(w, h))
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    for i, name in track(enumerate(_image_names(len(frames))), "sfm images", len(frames), progress):
        img = Image.fromarray(frames.load(i))
        if img.size != size:
            img = img.resize(size, Image.Resampling.LANCZOS)
        img.save(image_dir / name)


def run_sfm(
    frames: FrameSet, workspace: Path, opts: SfMOptions, progress: ProgressCallback = no_progress
) -> dict[str, Any]:
    """Sparse SfM of ``frames`` into ``workspace`` (reused when already finished).

    Layout: ``images/`` (``frame_00000.png``...), ``database.db``, ``sparse/<i>/`` (every
    model COLMAP made), ``model/`` (the largest one, when any), ``done.json``.

    Returns:
        The contents of ``done.json``: ``n_models``, ``model_sizes``, ``seconds``,
        ``matcher``, and ``cached`` (True when the workspace was reused).
    """
    import pycolmap

    cached = reuse_workspace(workspace, SFM_VERSION)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    image_dir, db = workspace / "images", workspace / "database.db"
    _write_images(frames, image_dir, opts.max_side, progress)
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_RADIAL"
    mode = pycolmap.CameraMode.SINGLE if opts.single_camera else pycolmap.CameraMode.PER_IMAGE
    n = len(frames)
    matcher = "exhaustive" if n <= opts.exhaustive_max else "sequential"
    with _quiet_colmap():
        progress("sfm features", 0, 1)
        pycolmap.extract_features(db, image_dir, camera_mode=mode, reader_options=reader)
        progress("sfm features", 1, 1)
        progress("sfm matching", 0, 1)
        match_features(db, matcher, opts.seed, opts.seq_overlap, opts.vocab_tree)
        progress("sfm matching", 1, 1)
        mapping = pycolmap.IncrementalPipelineOptions()
        mapping.random_seed = opts.seed
        mapping.mapper.random_seed = opts.seed
        mapping.triangulation.random_seed = opts.seed
        registered = [0]

        def step() -> None:
            registered[0] += 1
            progress("sfm mapping", min(registered[0], n), n)

        progress("sfm mapping", 0, n)
        models = pycolmap.incremental_mapping(
            db, image_dir, workspace / "sparse", mapping, next_image_callback=step
        )
        progress("sfm mapping", n, n)
    sizes = {int(i): int(r.num_reg_images()) for i, r in models.items()}
    if sizes:
        best = max(sizes, key=lambda i: (sizes[i], -i))
        (workspace / "model").mkdir()
        models[best].write(str(workspace / "model"))
    info = {
        "v": SFM_VERSION,
        "n_models": len(sizes),
        "model_sizes": sorted(sizes.values())[::-1],
        "matcher": matcher + ("+loops" if opts.vocab_tree and matcher == "sequential" else ""),
        "seconds": time.perf_counter() - t0,
    }
    (workspace / "done.json").write_text(json.dumps(info))
    info["cached"] = False
    return info


def sfm_visibility(workspace: Path, n_frames: int) -> Visibility:
    """Visibility from the model :func:`run_sfm` left in ``workspace`` (none: no points)."""
    import pycolmap

    model_dir = workspace / "model"
    if not has_complete_model(model_dir):
        return _compact([[] for _ in range(n_frames)], np.zeros(n_frames, bool), "sfm", None)
    rec = pycolmap.Reconstruction(str(model_dir))
    index = {name: i for i, name in enumerate(_image_names(n_frames))}
    mapping = {int(iid): index[im.name] for iid, im in rec.images.items() if im.name in index}
    return visibility_from_reconstruction(rec, n_frames, mapping, "sfm", model_dir)


def read_fused_vis(path: Path) -> list[np.ndarray]:
    """Read COLMAP's ``fused.ply.vis``: for each fused point, the workspace image indices."""
    data = Path(path).read_bytes()
    (n,) = struct.unpack_from("<Q", data, 0)
    off, out = 8, []
    for _ in range(n):
        (m,) = struct.unpack_from("<I", data, off)
        off += 4
        out.append(np.frombuffer(data, dtype="<u4", count=m, offset=off).astype(np.int64))
        off += 4 * m
    return out


def dense_visibility(
    workspace: Path, sparse: Visibility, image_to_frame: dict[str, int], image_dir: Path
) -> Visibility:
    """Dense visibility: undistortion, patch-match stereo, fusion (CUDA builds of pycolmap).

    Each fused point counts as seen by every image that fusion lists for it. The fused
    points' image indices follow the order of the undistorted model's registered images,
    as COLMAP's MVS workspace reads them.

    Args:
        workspace: Where ``dense/`` is written (reused when ``dense/done.json`` exists).
        sparse: The sparse visibility (its ``model_dir`` is the model to densify).
        image_to_frame: Model image name -> frame index.
        image_dir: The images the sparse model was made from.
    """
    import pycolmap

    dense = workspace / "dense"
    if not (dense / "done.json").is_file():
        if dense.exists():
            shutil.rmtree(dense)
        with _quiet_colmap():
            pycolmap.undistort_images(str(dense), str(sparse.model_dir), str(image_dir))
            pycolmap.patch_match_stereo(str(dense))
            pycolmap.stereo_fusion(str(dense / "fused.ply"), str(dense), output_type="PLY")
        (dense / "done.json").write_text(json.dumps({"v": SFM_VERSION}))
    rec = pycolmap.Reconstruction(str(dense / "sparse"))
    order = [rec.images[i].name for i in rec.reg_image_ids()]
    n = len(sparse.points)
    raw: list[list[int]] = [[] for _ in range(n)]
    for pid, seen in enumerate(read_fused_vis(dense / "fused.ply.vis")):
        for j in seen:
            frame = image_to_frame.get(order[int(j)]) if int(j) < len(order) else None
            if frame is not None:
                raw[frame].append(pid)
    vis = _compact(raw, sparse.registered.copy(), "dense", dense)
    return vis


def workspace_for(
    key: str, cache_root: Path | None, workdir: Path | None
) -> tuple[Path, tempfile.TemporaryDirectory[str] | None]:
    """The SfM workspace: under the cache, else the workdir, else a temporary folder."""
    if cache_root is not None:
        return Path(cache_root) / "sfm" / key, None
    if workdir is not None:
        return Path(workdir) / "sfm" / key, None
    tmp = tempfile.TemporaryDirectory(prefix="conmax3d-sfm-")
    return Path(tmp.name) / key, tmp
