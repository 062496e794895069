"""The report's figures.

Each function writes one image file and returns nothing. Photographic figures are JPEG
(small files for long runs), composed with Pillow (imported lazily); plots are SVG
(:mod:`conmax3d.explain.svgplot`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from conmax3d.explain.analysis import LEVELS, OUTLIER_RGB, concept_rgb
from conmax3d.explain.svgplot import SvgPlot

JPEG_QUALITY = 82


def resize(
    img: np.ndarray, width: int, height: int | None = None, *, nearest: bool = False
) -> np.ndarray:
    """``img`` scaled to ``width`` pixels wide (and ``height`` high; None: aspect kept)."""
    from PIL import Image

    h, w = img.shape[:2]
    if height is None:
        height = max(1, round(h * width / max(w, 1)))
    mode = Image.Resampling.NEAREST if nearest else Image.Resampling.LANCZOS
    pil = Image.fromarray(np.ascontiguousarray(img))
    return np.asarray(pil.resize((width, height), mode))


def read_image(path: Path) -> np.ndarray:
    """An image file as ``uint8 (H, W, 3)`` RGB."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def fit(img: np.ndarray, box: tuple[int, int], *, shrink_only: bool = False) -> np.ndarray:
    """``img`` scaled (aspect kept) to fit ``box`` = (width, height); with ``shrink_only``,
    an image that fits already is returned as it is."""
    h, w = img.shape[:2]
    scale = min(box[0] / w, box[1] / h)
    if shrink_only and scale >= 1:
        return img
    return resize(img, max(1, round(w * scale)), max(1, round(h * scale)))


def save_jpeg(img: np.ndarray, out: Path, box: tuple[int, int] | None = None) -> None:
    """Write ``img`` as a JPEG, scaled (aspect kept) to fit ``box`` = (width, height)."""
    from PIL import Image

    if box is not None:
        img = fit(img, box)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(img)).save(out, quality=JPEG_QUALITY, optimize=True)


def label_rgb(labels: np.ndarray, *, empty: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """``uint8 (h, w, 3)``: each pixel in its concept's colour (-1 grey, -2 ``empty``)."""
    if labels.size == 0:
        return np.zeros((*labels.shape, 3), np.uint8)
    lo = int(labels.min())
    # One colour per label value, then a table lookup (one pass over the pixels).
    lut = np.array(
        [
            empty if c == -2 else OUTLIER_RGB if c < 0 else concept_rgb(c)
            for c in range(lo, int(labels.max()) + 1)
        ],
        dtype=np.float64,
    )
    return np.round(lut * 255).astype(np.uint8)[labels - lo]


def coverage_curve(
    out: Path,
    curve: np.ndarray,
    k: int,
    *,
    ylabel: str,
    picks_coverage: Sequence[float | None] = (),
    title: str = "",
    label: str = "greedy coverage (best k frames for each k)",
) -> None:
    """Covered fraction against k, the chosen k and the k of each level in :data:`LEVELS`.

    Args:
        out: SVG to write.
        curve: Covered fraction for k = 1..N (already extended to the pool size).
        k: The chosen budget.
        ylabel: What the fraction counts.
        picks_coverage: Coverage after each actual pick (shown when it leaves the curve).
        title: Figure title.
        label: The curve's legend entry.
    """
    n = curve.size
    plot = SvgPlot(
        (0.0, n + 0.5),
        (0.0, 1.03),
        title=title,
        xlabel="number of selected frames k",
        ylabel=ylabel,
        integer_x=True,
        percent_y=True,
    )
    ks = np.arange(1, n + 1)
    xs, ys = np.concatenate([[0], ks]), np.concatenate([[0.0], curve])
    plot.line(xs, ys, color="#1f4e79", label=label)
    if n <= 60:
        plot.markers(xs, ys, color="#1f4e79", size=2.0)
    styles = {0.90: "2,3", 0.95: "6,4", 0.99: "8,3,2,3"}
    for lv in LEVELS:
        hit = np.nonzero(curve >= lv - 1e-12)[0]
        if hit.size:
            kk = int(hit[0]) + 1
            plot.hline(lv, color="#999999", dash=styles[lv])
            plot.markers([kk], [curve[kk - 1]], color="#555555", size=3.5)
            plot.text(kk, curve[kk - 1], f"{lv:.0%} at k={kk}", dx=6, dy=16, size=11)
    cov = [c for c in picks_coverage if c is not None]
    if (
        cov
        and len(cov) == len(picks_coverage)
        and np.max(np.abs(np.asarray(cov) - curve[: len(cov)])) > 1e-6
    ):
        plot.markers(
            np.arange(1, len(cov) + 1),
            cov,
            color="#d95f02",
            size=3.0,
            square=True,
            label="coverage of the actual picks",
        )
    if 1 <= k <= n:
        plot.vline(k, color="#c00000")
        plot.markers(
            [k],
            [curve[k - 1]],
            color="#c00000",
            size=5.5,
            label=f"chosen k = {k}: {curve[k - 1]:.1%}",
        )
    plot.save(out)


def frame_explanation(
    out: Path,
    frame: np.ndarray,
    labels: np.ndarray,
    new: np.ndarray,
    *,
    width: int = 320,
    title: str = "",
    against: str = "",
) -> None:
    """The paper's Figure 5 for one frame: the frame, its concepts, what it newly covers.

    Args:
        out: JPEG to write.
        frame: ``uint8 (H, W, 3)`` the frame (any resolution).
        labels: ``int (h, w)`` concept per bitmap pixel (-1 outlier, -2 no mask).
        new: ``int (h, w)`` concept a pixel is newly covered for (-2: nothing new).
        width: Long side of each panel in pixels.
        title: Figure title.
        against: What the difference map is computed against, for the panel title.
    """
    if frame.shape[0] > frame.shape[1]:  # portrait: the panel's height is the long side
        width = max(16, round(width * frame.shape[1] / frame.shape[0]))
    img = resize(frame, width)
    hh = img.shape[0]
    # The bitmaps may not have the frame's exact aspect (integer downscaling): stretch them
    # onto the frame's panel so that masks and frame line up.
    lab = resize(label_rgb(labels), width, hh, nearest=True)
    has = resize((labels > -2).astype(np.uint8) * 255, width, hh, nearest=True)[..., None] > 0
    overlay = np.where(has, 0.35 * img + 0.65 * lab, 0.5 * img).astype(np.uint8)
    diff = resize(label_rgb(new), width, hh, nearest=True)
    bw = resize(((new > -2) * 255).astype(np.uint8), width, hh, nearest=True)
    panels = [
        (img, "frame"),
        (overlay, "masks by concept\n(grey: outlier)"),
        (diff, f"newly covered, by concept\n{against.strip()}"),
        (np.repeat(bw[..., None], 3, axis=2), "newly covered\n(white)"),
    ]
    _compose(out, panels, title)


def _compose(out: Path, panels: Sequence[tuple[np.ndarray, str]], title: str) -> None:
    """Equal-size panels side by side, each with a centred (multi-line) title, as a JPEG.

    Pillow draws it directly: many times faster than a Matplotlib figure, which matters
    for runs that explain dozens of frames.
    """
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=13)
    ph, pw = panels[0][0].shape[:2]
    pad, gap, line = 8, 10, 16
    head = (line + 6 if title else 0) + 2 * line + 4
    canvas = Image.new(
        "RGB",
        (2 * pad + len(panels) * pw + (len(panels) - 1) * gap, head + ph + 2 * pad),
        (255, 255, 255),
    )
    draw = ImageDraw.Draw(canvas)
    if title:
        draw.text((canvas.width / 2, pad), title, fill=(20, 20, 20), font=font, anchor="ma")
    for j, (im, name) in enumerate(panels):
        x = pad + j * (pw + gap)
        for r, text in enumerate(name.split("\n")[:2]):
            y = pad + (line + 6 if title else 0) + r * line
            draw.text((x + pw / 2, y), text, fill=(40, 40, 40), font=font, anchor="ma")
        canvas.paste(Image.fromarray(np.ascontiguousarray(im)), (x, pad + head))
        draw.rectangle((x - 1, pad + head - 1, x + pw, pad + head + ph), outline=(60, 60, 60))
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(out, quality=JPEG_QUALITY, optimize=True)


def crop_row(
    out: Path, crops: Sequence[np.ndarray], *, height: int = 84, gap: int = 4, max_width: int = 1000
) -> None:
    """Mask crops side by side at one height, on white (one gallery row).

    The row is scaled down to at most ``max_width`` pixels so that it fits the page.
    """
    from PIL import Image

    widths = [max(1.0, min(c.shape[1] * height / max(c.shape[0], 1), 3.0 * height)) for c in crops]
    total = sum(widths) + gap * max(len(crops) - 1, 0)
    scale = min(1.0, max_width / total) if total > 0 else 1.0
    th = max(8, round(height * scale))
    tiles = []
    for c, tw in zip(crops, widths, strict=True):
        mode = Image.Resampling.NEAREST if c.shape[0] < th / 2 else Image.Resampling.BILINEAR
        img = Image.fromarray(np.ascontiguousarray(c))
        tiles.append(img.resize((max(1, round(tw * scale)), th), mode))
    canvas = Image.new(
        "RGB",
        (max(sum(t.width for t in tiles) + gap * max(len(tiles) - 1, 0), 1), th),
        (255, 255, 255),
    )
    x = 0
    for t in tiles:
        canvas.paste(t, (x, 0))
        x += t.width + gap
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(out, quality=JPEG_QUALITY, optimize=True)


def distance_histogram(
    out: Path,
    dist: np.ndarray,
    same: np.ndarray,
    other: np.ndarray,
    *,
    n_segments: int,
    n_sampled: int,
) -> None:
    """Histogram (SVG) of pairwise embedding distances, all pairs and split by concept."""
    hi = float(dist.max()) if dist.size else 1.0
    bins = np.linspace(0.0, max(hi, 1e-6) * 1.02, 61)
    series = [
        (dist, "#bbbbbb", True, f"all pairs ({dist.size:,})"),
        (same, "#d95f02", False, f"same concept ({same.size:,})"),
        (other, "#1f4e79", False, f"different concepts ({other.size:,})"),
    ]
    dens = [np.histogram(v, bins=bins, density=True)[0] if v.size else None for v, *_ in series]
    top = max([float(d.max()) for d in dens if d is not None] + [1e-9]) * 1.05
    sub = (
        f"{n_sampled:,} of {n_segments:,} segments sampled"
        if n_sampled < n_segments
        else f"all {n_segments:,} segments"
    )
    plot = SvgPlot(
        (0.0, float(bins[-1])),
        (0.0, top),
        height=380,
        title=f"Pairwise embedding distances ({sub})",
        xlabel="Euclidean distance between segment embeddings (L2-normalised: 0 to 2)",
        ylabel="density",
        legend_at="upper left",
    )
    for d, (_, color, filled, label) in zip(dens, series, strict=True):
        if d is not None:
            plot.histogram(bins, d, color=color, filled=filled, label=label)
    plot.save(out)


def camera_topview(out: Path, centers: np.ndarray, picks: Sequence[int]) -> None:
    """Camera centres (SVG) on their two main axes (PCA), the selected ones numbered by rank."""
    c = np.asarray(centers, dtype=np.float64)
    c = c - c.mean(0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    xy = c @ vt[:2].T if c.shape[0] > 1 else np.zeros((c.shape[0], 2))
    width, height = 650, 550
    # Equal scales on both axes: widen the range that is short for its side.
    lo, hi = (xy.min(0), xy.max(0)) if len(xy) else (np.zeros(2), np.ones(2))
    span = np.maximum(hi - lo, 1e-9) * 1.1
    mid = (lo + hi) / 2
    area = np.array([width - SvgPlot.LEFT - SvgPlot.RIGHT, height - SvgPlot.TOP - SvgPlot.BOTTOM])
    scale = float(np.max(span / area))
    half = area * scale / 2
    plot = SvgPlot(
        (mid[0] - half[0], mid[0] + half[0]),
        (mid[1] - half[1], mid[1] + half[1]),
        width=width,
        height=height,
        title="Camera positions, top view",
        xlabel="main axis 1 of the camera centres",
        ylabel="main axis 2",
        legend_at="upper right",
    )
    plot.line(xy[:, 0], xy[:, 1], color="#cccccc", width=0.8)  # capture order
    plot.markers(
        xy[:, 0], xy[:, 1], color="#aaaaaa", size=2.5, label="all frames (line: input order)"
    )
    p = np.asarray(list(picks), dtype=int)
    if p.size:
        plot.markers(
            xy[p, 0],
            xy[p, 1],
            color="#c00000",
            size=5.0,
            edge="#ffffff",
            label="selected (number: pick order)",
        )
        if p.size <= 60:
            for r, i in enumerate(p.tolist(), start=1):
                plot.text(xy[i, 0], xy[i, 1], str(r), dx=5, dy=-4, size=10, color="#800000")
    plot.save(out)
