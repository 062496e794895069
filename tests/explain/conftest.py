"""A synthetic but self-consistent selection run, written exactly as docs/selection-schema.md says.

The scene is a long strip of textured objects (each object type is one concept) under a
sky and above the ground; frame ``i`` is a camera panning along it. Segments are the
visible parts of the objects (plus a few random outlier blobs), the coverage bitmaps are
their masks at a quarter of the working resolution, and the picks, gains and curve come
from the real greedy engine (``conmax3d.selectors.greedy``) over (concept, pixel) elements.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conmax3d.selectors.greedy import farthest_fill, greedy_lazy

N_TYPES = 10  # object types; concepts 0 (sky) and 1 (ground) come first


def _render_world(n: int, rng: np.random.Generator, width: int, height: int, step: int):
    world_w = width + step * (n - 1)
    objs = []
    x = int(rng.integers(0, width // 3))
    while x < world_w:
        w = int(rng.integers(width // 8, width // 3))
        h = int(rng.integers(height // 5, height // 2))
        y = int(rng.integers(height // 6, height - h - height // 10))
        objs.append((x, y, w, h, int(rng.integers(0, N_TYPES))))
        x += w + int(rng.integers(width // 12, width // 3))
    return objs


def _type_colour(t: int) -> np.ndarray:
    hue = (t * 0.137 + 0.05) % 1.0
    import colorsys

    return np.array(colorsys.hsv_to_rgb(hue, 0.7, 0.85)) * 255


#: The selector a synthetic concept run names: its picks are the concept-pixel greedy alone.
CONCEPTS = "conmax3d-concepts"


def make_run(
    out: Path,
    *,
    n_frames: int = 24,
    k: int = 5,
    method: str = CONCEPTS,
    size: tuple[int, int] = (256, 192),
    down: int = 4,
    seed: int = 0,
    emb_dim: int = 32,
) -> Path:
    """Write a run folder for ``method`` (:data:`CONCEPTS`, "fvs", "pcm" or "random") into
    ``out``."""
    rng = np.random.default_rng(seed)
    W, H = size
    h, w = H // down, W // down
    step = max(2, W // 10)
    objs = _render_world(n_frames, rng, W, H, step)
    yy, xx = np.mgrid[0:H, 0:W]
    horizon = int(H * 0.62)
    frames, seg_frame, seg_label, seg_area, seg_bbox, seg_bits = [], [], [], [], [], []
    for i in range(n_frames):
        off = i * step
        img = np.empty((H, W, 3), np.float64)
        img[:horizon] = [135, 180, 230]
        img[horizon:] = [120, 100, 70]
        img += 12 * np.sin((xx + off) / 7.0)[..., None] * (yy >= horizon)[..., None]
        masks = [(yy < horizon, 0), (yy >= horizon, 1)]
        for x0, y0, ow, oh, t in objs:
            a, b = max(x0 - off, 0), min(x0 + ow - off, W)
            if b - a < 3:
                continue
            m = np.zeros((H, W), bool)
            m[y0 : y0 + oh, a:b] = True
            stripes = 20 * np.sin((np.arange(a, b) + off) * (0.2 + 0.05 * t))[None, :, None]
            img[y0 : y0 + oh, a:b] = _type_colour(t) + stripes
            masks.append((m, 2 + t))
        for _ in range(int(rng.integers(0, 3))):  # outlier blobs
            cx, cy, r = int(rng.integers(0, W)), int(rng.integers(0, H)), int(rng.integers(4, 12))
            m = (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
            img[m] = rng.integers(0, 255, 3)
            masks.append((m, -1))
        frames.append(np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8))
        for m, lab in masks:
            ys, xs = np.nonzero(m)
            seg_frame.append(i)
            seg_label.append(lab)
            seg_area.append(int(m.sum()))
            seg_bbox.append([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
            seg_bits.append(np.packbits(m[down // 2 :: down, down // 2 :: down].reshape(-1)))
    seg_label_a = np.asarray(seg_label, np.int32)
    used = np.unique(seg_label_a[seg_label_a >= 0])  # contiguous labels, as HDBSCAN gives
    seg_label_a = np.where(seg_label_a >= 0, np.searchsorted(used, seg_label_a), -1)
    seg_label_a = seg_label_a.astype(np.int32)
    seg_frame_a = np.asarray(seg_frame, np.int32)
    bitmaps = np.stack(seg_bits)
    n_concepts = int(seg_label_a.max()) + 1
    # Greedy over (concept, pixel) elements.
    items = []
    for i in range(n_frames):
        ids = []
        for s in np.nonzero((seg_frame_a == i) & (seg_label_a >= 0))[0]:
            px = np.nonzero(np.unpackbits(bitmaps[s], count=h * w))[0]
            ids.append(seg_label_a[s] * h * w + px)
        items.append(np.unique(np.concatenate(ids)))
    n_el = n_concepts * h * w
    steps = greedy_lazy(items, n_el, n_frames)
    total_all = steps[-1].total
    curve = [s.total / total_all for s in steps]
    thumbs = np.stack([f[down // 2 :: down, down // 2 :: down] for f in frames])
    centers = np.stack(
        [np.arange(n_frames) * 0.1, 0.02 * np.sin(np.arange(n_frames)), np.zeros(n_frames)], 1
    ) + rng.normal(0, 0.01, (n_frames, 3))
    k_eff = min(k, n_frames)
    picks: list[dict[str, Any]] = []
    if method in (CONCEPTS, "pcm"):
        chosen = [s.item for s in steps[:k_eff]]
        # The fill rule's frame descriptor: a tiny image (8x8-block means of the thumbnail),
        # a few hundred numbers a frame like the pipeline's mean embeddings; the whole
        # thumbnail (~9k numbers) made a 1000-frame run spend a minute in the fill.
        b = min(8, h, w)
        tiny = thumbs[:, : h // b * b, : w // b * b].reshape(n_frames, h // b, b, w // b, b, 3)
        filled = farthest_fill(
            tiny.mean((2, 4)).reshape(n_frames, -1), chosen, range(n_frames), k_eff - len(chosen)
        )
        seen: set[int] = set()
        for r, s in enumerate(steps[:k_eff]):
            cs = {int(c) for c in np.unique(items[s.item] // (h * w))}
            picks.append(
                {
                    "index": s.item,
                    "gain": float(s.gain),
                    "coverage": curve[r],
                    "new_concepts": sorted(cs - seen),
                    "filled": False,
                    "score": None,
                }
            )
            seen |= cs
        for f in filled:
            picks.append(
                {
                    "index": f,
                    "gain": 0.0,
                    "coverage": 1.0,
                    "new_concepts": [],
                    "filled": True,
                    "score": None,
                }
            )
        if method == "pcm":
            for p in picks:
                p["new_concepts"] = []
    elif method == "fvs":
        order = [0]
        d = np.linalg.norm(centers - centers[0], axis=1)
        while len(order) < k_eff:
            j = int(np.argmax(d))
            order.append(j)
            d = np.minimum(d, np.linalg.norm(centers - centers[j], axis=1))
        picks = [
            {
                "index": j,
                "gain": None,
                "coverage": None,
                "new_concepts": [],
                "filled": False,
                "score": None,
            }
            for j in order
        ]
    else:
        order = rng.choice(n_frames, k_eff, replace=False).tolist()
        picks = [
            {
                "index": int(j),
                "gain": None,
                "coverage": None,
                "new_concepts": [],
                "filled": False,
                "score": None,
            }
            for j in order
        ]
    names = [f"image{i:03d}.png" for i in range(n_frames)]
    out.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    (out / "images").mkdir(exist_ok=True)
    for r, p in enumerate(picks, start=1):
        p.update(
            rank=r,
            name=names[p["index"]],
            source=f"/data/scene/{names[p['index']]}",
            frame_number=None,
            timestamp=None,
        )
        # Fast zlib level: the noisy frames hardly compress, and level 6 took longer than
        # the report writer does on a 1000-frame run.
        Image.fromarray(frames[p["index"]]).save(
            out / "images" / names[p["index"]], compress_level=1
        )
    (out / "image_list.txt").write_text("".join(p["name"] + "\n" for p in picks))
    artifacts = {}
    (out / "artifacts").mkdir(exist_ok=True)
    if method == CONCEPTS:
        cent = rng.normal(size=(n_concepts, emb_dim))
        emb = np.where(seg_label_a[:, None] >= 0, cent[np.maximum(seg_label_a, 0)], 0)
        emb = emb + rng.normal(0, 0.5, (len(seg_label_a), emb_dim))
        emb /= np.linalg.norm(emb, axis=1, keepdims=True)
        order_a = np.asarray([s.item for s in steps], np.int32)
        np.savez(
            out / "artifacts" / f"{CONCEPTS}.npz",
            frame_hw=np.array([H, W]),
            bitmap_hw=np.array([h, w]),
            seg_frame=seg_frame_a,
            seg_label=seg_label_a,
            seg_area=np.asarray(seg_area, np.int32),
            seg_bbox=np.asarray(seg_bbox, np.int32),
            seg_bitmap=bitmaps,
            embeddings=emb.astype(np.float16),
            reduced=emb[:, :5].astype(np.float32),
            thumbs=thumbs,
            curve_order=order_a,
            curve=np.asarray(curve),
        )
        artifacts[CONCEPTS] = f"artifacts/{CONCEPTS}.npz"
    elif method == "fvs":
        np.savez(out / "artifacts" / "fvs.npz", centers=centers)
        artifacts["fvs"] = "artifacts/fvs.npz"
    n_out = int((seg_label_a < 0).sum())
    stats: dict[str, Any] = {}
    if method == CONCEPTS:
        stats = {
            "n_segments": len(seg_label_a),
            "n_concepts": n_concepts,
            "outlier_fraction": n_out / len(seg_label_a),
        }
    selection = {
        "schema_version": 1,
        "conmax3d_version": "0.1.0",
        "created": "2026-12-13T12:00:00Z",
        "method": method,
        "k_requested": k,
        "k": len(picks),
        "params": {"seed": seed}
        | ({"segmenter": "synthetic", "min_cluster_size": 3} if method == CONCEPTS else {}),
        "input": {
            "path": "/data/scene",
            "kind": "images",
            "n_frames": n_frames,
            "size": [W, H],
            "fingerprint": "0" * 64,
            "frames": [
                {"index": i, "name": n, "source": f"/data/scene/{n}", "sha256": f"{i:064x}"}
                for i, n in enumerate(names)
            ],
            "skipped": [],
        },
        "pool": None,
        "picks": picks,
        "stats": stats,
        "timings": {"segment": 1.5, "embed": 2.25, "cluster": 0.5, "select": 0.01, "total": 4.26},
        "curve": curve if method in (CONCEPTS, "pcm") else None,
        "artifacts": artifacts,
        "warnings": [],
    }
    (out / "selection.json").write_text(json.dumps(selection, indent=1))
    return out


class _Collect(HTMLParser):
    """Every tag with its attributes, the text of each id'd element, and tag balance."""

    VOID = frozenset({"img", "meta", "br", "link", "input", "hr"})

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.stack: list[str] = []
        self.text_by_id: dict[str, str] = {}
        self._open_ids: list[tuple[str, int]] = []
        self.errors: list[str] = []
        self.texts: list[str] = []

    def handle_starttag(self, tag, attrs):
        d = dict(attrs)
        self.tags.append((tag, d))
        if tag not in self.VOID:
            self.stack.append(tag)
            if d.get("id"):
                self._open_ids.append((d["id"], len(self.stack)))
                self.text_by_id[d["id"]] = ""

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unbalanced </{tag}> (open: {self.stack[-3:]})")
            return
        depth = len(self.stack)
        self.stack.pop()
        self._open_ids = [(i, d) for i, d in self._open_ids if d != depth]

    def handle_data(self, data):
        self.texts.append(data)
        for i, _ in self._open_ids:
            self.text_by_id[i] += data


def _parse(path: Path) -> _Collect:
    p = _Collect()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def check_report_page(report: Path) -> _Collect:
    """The common checks: parses, balanced, images exist under report/, nothing remote."""
    page = _parse(report)
    assert not page.errors, page.errors[:5]
    assert not page.stack, f"unclosed tags: {page.stack}"
    srcs = [a["src"] for t, a in page.tags if t == "img"]
    assert srcs
    for src in srcs:
        assert not re.match(r"^[a-z]+:", src), f"non-local image {src}"
        assert (report.parent / src).is_file(), f"missing image {src}"
        assert src.startswith("report/")
    assert not any(t in ("script", "link", "iframe") for t, _ in page.tags)
    assert "http://" not in report.read_text() and "https://" not in report.read_text()
    return page


@pytest.fixture
def check_page() -> Callable[[Path], _Collect]:
    """The checks every report page passes (returns the parsed page)."""
    return check_report_page


@pytest.fixture
def synthetic_run() -> Callable[..., Path]:
    """The run writer: ``synthetic_run(out_dir, n_frames=..., k=..., method=...)``."""
    return make_run


@pytest.fixture(scope="session")
def data_dir() -> Path:
    root = Path(
        os.environ.get(
            "CONMAX3D_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"
        )
    )
    if not root.is_dir():
        pytest.skip(f"real data not found at {root} (set CONMAX3D_DATA)")
    return root
