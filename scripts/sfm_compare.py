"""Compare the SfM poses of a video with a shipped COLMAP model of some of its frames.

Usage::

    python scripts/sfm_compare.py VIDEO_OR_FOLDER REFERENCE_SCENE [--long-side 640]

``REFERENCE_SCENE`` is a scene folder with ``sparse/0`` (images.bin) and an image folder
(e.g. ``handheld_yhuoyuh/beer``, whose 71 ``images_2`` frames are frames of ``Beer.mp4``).
Each reference image is matched to the video frame with the nearest grey 48-px thumbnail
(mean squared difference); the SfM camera centres of the matched frames are aligned to the
reference ones by a least-squares similarity (Umeyama), and the script prints one JSON
line: matches, median / max rotation error (degrees) and camera-centre error (in units of
the reference's RMS camera distance to the centroid) after the alignment. The SfM model is
the one the benchmark caches (``scripts/sfm_scene.py`` makes it).

A model can be broken into pieces that are each consistent but flipped against each other
(the two-fold ambiguity of a dominant plane, here the tiled floor): between two consecutive
matched frames the viewing direction turns by more than ``--break-deg`` degrees. Such
breaks are listed for both models, and the alignment is also made separately on each run
of at least 5 matched frames that has a break in neither model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from conmax3d.bench.harness.sfm_scene import SfMSceneOptions, sfm_cameras, view_breaks
from conmax3d.cache import default_cache_dir
from conmax3d.features.motion import grey_thumbnail
from conmax3d.selectors.sfm import sfm_workspace_key
from conmax3d.sources import open_source


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, R, t)`` minimising ``sum |s R src_i + t - dst_i|^2`` (Umeyama 1991)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    sign = np.eye(3)
    sign[2, 2] = np.sign(np.linalg.det(u @ vt))
    r = u @ sign @ vt
    s = float(np.trace(np.diag(d) @ sign) / a.var(0).sum())
    return s, r, mu_d - s * r @ mu_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("scene", type=Path)
    ap.add_argument("reference", type=Path)
    ap.add_argument("--long-side", type=int, default=640)
    ap.add_argument("--break-deg", type=float, default=30.0)
    args = ap.parse_args()
    import pycolmap

    cache = default_cache_dir()
    frames = open_source(args.scene, long_side=args.long_side, cache_dir=cache)
    opts = SfMSceneOptions(long_side=args.long_side)
    ws = cache / "sfm" / sfm_workspace_key(frames, opts.sfm_options())
    cams, registered = sfm_cameras(ws / "model", len(frames), frames.size)
    reg_idx = np.flatnonzero(registered)
    c2w_sfm = np.full((len(frames), 4, 4), np.nan)
    c2w_sfm[reg_idx] = cams.c2w

    ref = open_source(args.reference, long_side=args.long_side)
    vid = np.stack([grey_thumbnail(frames.load(i), 48) for i in range(len(frames))])
    match = {}
    for j in range(len(ref)):
        t = grey_thumbnail(ref.load(j), 48)
        if t.shape != vid.shape[1:]:
            raise SystemExit(f"thumbnail shapes differ: {t.shape} vs {vid.shape[1:]}")
        d = ((vid - t) ** 2).mean(axis=(1, 2))
        match[ref.records[j].name] = (int(np.argmin(d)), float(np.sort(d)[0]), float(np.sort(d)[1]))
    rec = pycolmap.Reconstruction(str(args.reference / "sparse" / "0"))
    pairs = []
    for im in rec.images.values():
        if im.name not in match or not im.has_pose:
            continue
        f = match[im.name][0]
        if not registered[f]:
            continue
        w2c = np.eye(4)
        w2c[:3] = im.cam_from_world().matrix()
        pairs.append((im.name, f, np.linalg.inv(w2c), c2w_sfm[f]))
    pairs.sort()
    ref_c2w = np.stack([p[2] for p in pairs])
    sfm_c2w = np.stack([p[3] for p in pairs])
    frames_matched = [p[1] for p in pairs]
    breaks_ref = view_breaks(ref_c2w, args.break_deg)
    breaks_sfm = view_breaks(sfm_c2w, args.break_deg)
    cuts = sorted(set(breaks_ref) | set(breaks_sfm))
    pieces = np.split(np.arange(len(pairs)), [c + 1 for c in cuts])
    per_piece = [
        {
            "frames": [frames_matched[q[0]], frames_matched[q[-1]]],
            "n": len(q),
            **aligned_errors(sfm_c2w[q], ref_c2w[q]),
        }
        for q in pieces
        if len(q) >= 5
    ]
    print(
        json.dumps(
            {
                "reference_images": len(rec.images),
                "matched_registered": len(pairs),
                "matched_frames_increasing": bool(np.all(np.diff(frames_matched) > 0)),
                "match_mse_max": max(m[1] for m in match.values()),
                "sfm_registered": int(registered.sum()),
                "sfm_frames": len(frames),
                "view_breaks_reference_after_frame": [frames_matched[b] for b in breaks_ref],
                "view_breaks_sfm_after_frame": [frames_matched[b] for b in breaks_sfm],
                "all": aligned_errors(sfm_c2w, ref_c2w),
                "pieces": per_piece,
                "centre_err_unit": "RMS distance of the reference cameras to their centroid",
            }
        )
    )


def aligned_errors(sfm: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Rotation (degrees) and centre errors after the similarity that best maps the SfM
    centres onto the reference ones; centre errors in RMS reference radii."""
    ref_c, sfm_c = ref[:, :3, 3], sfm[:, :3, 3]
    s, r, t = umeyama(sfm_c, ref_c)
    aligned = (s * (r @ sfm_c.T)).T + t
    scale = float(np.sqrt(((ref_c - ref_c.mean(0)) ** 2).sum(1).mean()))
    cerr = np.linalg.norm(aligned - ref_c, axis=1) / scale
    rel = np.einsum("nji,njk->nik", r @ sfm[:, :3, :3], ref[:, :3, :3])
    rerr = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return {
        "rotation_err_deg_median": float(np.median(rerr)),
        "rotation_err_deg_max": float(np.max(rerr)),
        "centre_err_median": float(np.median(cerr)),
        "centre_err_max": float(np.max(cerr)),
        "scale": s,
    }


if __name__ == "__main__":
    main()
