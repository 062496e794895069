"""The ConMax3D sections of the report: frame explanations (Figure 5), the concept and
outlier galleries (Figures 6 and 7) and the embedding-distance histogram (Figure 4).

Each function appends one section to a :class:`~conmax3d.explain.page.Page` and writes its
figures; a run without ConMax3D artifacts gets none of them.
"""

from __future__ import annotations

import numpy as np

from conmax3d.explain import analysis as an
from conmax3d.explain import figures as fg
from conmax3d.explain.htmlparts import chip, esc
from conmax3d.explain.page import Page


def explanations(page: Page, extra: list[int], max_explained: int) -> None:
    """Figure 5 for the first ``max_explained`` picks and for each frame of ``extra``."""
    run = page.run
    if run.conmax3d is None:
        if extra:
            page.parts.append(
                "<div class='warn'>Frame explanations need the ConMax3D "
                "artifacts, which this run does not have.</div>"
            )
        return
    hw = run.bitmap_hw
    picks = run.picks
    rank_of = {int(p["index"]): r for r, p in enumerate(picks)}
    wanted = [r for r in range(min(max_explained, len(picks)))]
    wanted += [rank_of[i] for i in extra if i in rank_of and rank_of[i] not in wanted]
    diffs = an.pick_differences(run, limit=max(wanted) + 1 if wanted else 0)
    figs, mismatch = [], []
    for r in wanted:
        p, idx = picks[r], int(picks[r]["index"])
        new = diffs[r]
        total = int(sum(int(m.sum()) for m in new.values()))
        if p.get("gain") is not None and abs(float(p["gain"]) - total) > 0.5:
            mismatch.append(idx)
        figs.append(
            explain_one(
                page,
                idx,
                new,
                hw,
                f"pick #{r + 1}: {run.names[idx]}",
                " (vs earlier picks)",
                total,
                f"against the {r} frame(s) picked before it"
                if r
                else "(the first pick: everything it shows is new)",
                rank=r + 1,
            )
        )
    others = [i for i in extra if i not in rank_of]
    if others:
        covered = an.covered_by(run, run.pick_indices)
        for idx in others:
            new = an.new_pixels(an.frame_concepts(run, idx), covered)
            total = int(sum(int(m.sum()) for m in new.values()))
            figs.append(
                explain_one(
                    page,
                    idx,
                    new,
                    hw,
                    f"frame {idx}: {run.names[idx]} (not selected)",
                    " (vs the selection)",
                    total,
                    f"against all {len(picks)} selected frames: what adding it would bring",
                )
            )
    note = (
        f"<p class='sub'>The first {max_explained} picks are explained; pass "
        "explain=[...] (CLI: --explain FRAME) for others.</p>"
        if len(picks) > max_explained
        else ""
    )
    warn = (
        f"<div class='warn'>The stored bitmaps give a different gain than "
        f"selection.json for frame(s) {mismatch[:10]}: the selector may weight "
        "pixels, or the artifacts do not belong to this selection.</div>"
        if mismatch
        else ""
    )
    page.parts.append(
        "<h2 id='why'>Why each frame was picked</h2><p class='cap'>For each frame: the "
        "frame; its segment masks coloured by concept (grey: outlier segments, which "
        "count for nothing); and the difference map, the pixels it newly covers for each "
        "concept, in colour and in black and white. A pixel counts as new for a concept "
        "when no frame chosen earlier shows that concept there. A frame with a large "
        "white area adds much; a dark map means the frame is mostly redundant.</p>"
        + warn
        + "".join(figs)
        + note
    )


def explain_one(
    page: Page,
    idx: int,
    new: dict[int, np.ndarray],
    hw: tuple[int, int],
    title: str,
    against: str,
    total: int,
    caption: str,
    rank: int | None = None,
) -> str:
    """Draw one frame's explanation and return its ``<figure>``."""
    run = page.run
    img = page.frame_image(idx)
    labels = an.concept_map(run, idx)
    if img is None:
        img = np.full((*hw, 3), 128, dtype=np.uint8)
    name = f"explain_{idx:05d}.jpg"
    fg.frame_explanation(
        page.fig_dir / name,
        img,
        labels,
        an.difference_map(new, hw),
        title=title,
        against=against,
    )
    per = sorted(((int(m.sum()), c) for c, m in new.items()), reverse=True)
    chips = "".join(chip(c, f"c{c}: {n:,}") for n, c in per[:30])
    attrs = f"data-index='{idx}' data-new='{total}'" + (
        f" data-rank='{rank}'" if rank is not None else ""
    )
    return (
        f"<figure class='fig explain' {attrs}><img src='{page.rel(name)}' "
        f"alt='explanation of frame {idx}'><figcaption><b>{esc(title)}</b>: newly "
        f"covers <b>{total:,}</b> concept-pixels {esc(caption)}"
        + (f", in {len(new)} concept(s) (new pixels per concept): {chips}" if new else ".")
        + "</figcaption></figure>"
    )


def gallery(page: Page, max_gallery: int, per_row: int) -> None:
    """Figure 7 (one row of example masks per concept) and Figure 6 (outliers)."""
    run = page.run
    arr = run.conmax3d
    if arr is None:
        return
    stats = an.concept_stats(run)
    rows = []
    for s in stats[:max_gallery]:
        segs = an.examples(run, s.concept, per_row)
        name = f"concept_{s.concept:04d}.jpg"
        fg.crop_row(page.fig_dir / name, [an.segment_crop(run, g) for g in segs], max_width=900)
        rows.append(
            f"<tr data-concept='{s.concept}'><td class='lab'>"
            f"{chip(s.concept, f'concept {s.concept}')}<br>{s.n_segments} "
            f"segments in {s.n_frames} frames</td><td><img src='{page.rel(name)}'"
            f" alt='concept {s.concept}'></td></tr>"
        )
    labels = np.asarray(arr["seg_label"])
    n_out = int((labels < 0).sum())
    out_row = ""
    if n_out:
        segs = an.examples(run, -1, per_row)
        fg.crop_row(
            page.fig_dir / "outliers.jpg",
            [an.segment_crop(run, g) for g in segs],
            max_width=900,
        )
        out_row = (
            f"<h3>Outliers</h3><p class='cap'>{n_out:,} of {labels.size:,} segments "
            f"({n_out / max(labels.size, 1):.1%}) were close to no concept; they "
            "count for nothing in the coverage. The largest ones (one per frame) are "
            "shown: if they are important objects, the clustering was too strict."
            "</p><table class='gallery'><tr data-concept='-1'><td class='lab'>"
            f"{chip(-1, 'outliers')}</td><td><img src='{page.rel('outliers.jpg')}'"
            " alt='outlier masks'></td></tr></table>"
        )
    more = (
        f"<p class='sub'>{max_gallery} of {len(stats)} concepts shown (those in the "
        "most frames).</p>"
        if len(stats) > max_gallery
        else ""
    )
    page.parts.append(
        "<h2 id='concepts'>Concepts</h2><p class='cap'>A concept is a cluster of "
        "segments whose embeddings are close: ideally one object or material seen from "
        "several views. Each row shows example masks of one concept from different frames "
        f"(the thumbnail inside the mask; outside it, dimmed). {len(stats)} concepts from "
        f"{labels.size:,} segments; rows start with the concepts seen in the most frames, "
        "and the colour chip is the concept's colour in every figure of this page. A row "
        "mixing unrelated things means concepts are too "
        "coarse; the same thing split over several rows means too fine.</p>"
        f"<table class='gallery' id='gallery'>{''.join(rows)}</table>{more}{out_row}"
    )


def distances(page: Page, seed: int) -> None:
    """Figure 4: the histogram of pairwise segment-embedding distances."""
    arr = page.run.conmax3d
    if arr is None or "embeddings" not in arr or len(arr["embeddings"]) < 2:
        return
    emb = arr["embeddings"]
    dist, same, other = an.pairwise_distances(emb, arr["seg_label"], seed=seed)
    n_sampled = min(len(emb), 1500)
    fg.distance_histogram(
        page.fig_dir / "distances.svg",
        dist,
        same,
        other,
        n_segments=len(emb),
        n_sampled=n_sampled,
    )
    verdict = ""
    if same.size and other.size:
        verdict = (
            f" Here the median distance is {np.median(same):.2f} within a concept "
            f"and {np.median(other):.2f} between concepts."
        )
    page.parts.append(
        "<h2 id='embeddings'>Embedding distances</h2><figure class='fig'>"
        f"<img src='{page.rel('distances.svg')}' alt='pairwise embedding distances'>"
        "<figcaption>Distances between the embeddings of pairs of segments (the "
        "embedder's L2-normalised vectors, before the reduction that HDBSCAN clusters "
        "on). An embedder "
        "that tells things apart gives a spread-out histogram, with pairs of the same "
        "concept (orange) clearly closer than pairs of different concepts (blue); one "
        "narrow peak means every segment looks alike to it, and the concepts will be "
        f"arbitrary.{esc(verdict)}</figcaption></figure>"
    )
