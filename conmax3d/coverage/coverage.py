"""The ConMax3D objective as a coverage instance: frame -> set of (concept, pixel) pairs.

P(i, c) is the set of bitmap cells of frame i covered by its segments of concept c. The
utility of adding frame i to the selection S is

    U(S, i) = | union over c in C(i) of ( P(i, c) minus union over s in S of P(s, c) ) |

counted over (concept, pixel) pairs, i.e. element ``c * h * w + p``. With segmenters that
partition the image (felzenszwalb, slic) no pixel carries two concepts, so this equals the
paper's count of pixel positions exactly; with overlapping masks (SAM) a pixel newly covered
in two concepts counts twice, which keeps U the marginal gain of a coverage function and
so monotone submodular.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def element_dtype(n_elements: int) -> type[np.signedinteger]:
    """The narrowest of int32 and int64 that holds element ids below ``n_elements``.

    Element ids are the largest per-frame arrays the selector holds (one per covered cell
    and concept); int32 halves them, and the greedy engine uses them as they are.
    """
    return np.int32 if n_elements <= np.iinfo(np.int32).max else np.int64


def element_count(seg_label: np.ndarray, n_pix: int) -> int:
    """Number of (concept, cell) element ids for these labels (at least 1)."""
    n_concepts = int(seg_label.max()) + 1 if seg_label.size else 0
    return max(1, n_concepts * n_pix)


def concept_elements(
    seg_frame: np.ndarray, seg_label: np.ndarray, bits: np.ndarray, n_pix: int, n_frames: int
) -> tuple[list[np.ndarray], int]:
    """Element ids each frame covers.

    Args:
        seg_frame: ``(S,)`` frame of each segment.
        seg_label: ``(S,)`` concept of each segment (``-1``: outlier, ignored).
        bits: ``uint8 (S, ceil(n_pix / 8))`` segment masks at the bitmap resolution, each
            row ``np.packbits`` of the flattened mask
            (:func:`conmax3d.features.segment_table.pack_bitmaps`).
        n_pix: Cells of one bitmap (``h * w``).
        n_frames: Number of frames.

    Returns:
        ``(items, n_elements)``: ``items[i]`` the sorted unique element ids of frame ``i``
        (int32 when they fit, see :func:`element_dtype`).
    """
    n_el = element_count(seg_label, n_pix)
    dtype = element_dtype(n_el)
    items = [np.zeros(0, dtype) for _ in range(n_frames)]
    # One frame at a time (its segments in table order), so only one frame's per-segment
    # arrays exist at once.
    keep = np.flatnonzero(seg_label >= 0)
    keep = keep[np.argsort(seg_frame[keep], kind="stable")]
    bounds = np.flatnonzero(np.diff(seg_frame[keep])) + 1
    for group in np.split(keep, bounds) if keep.size else []:
        # A frame's segments of one concept OR-ed together, the concepts in increasing
        # order: their ids are then sorted and distinct without a sort (np.unique was most
        # of this function's time, and of a warm report's).
        group = group[np.argsort(seg_label[group], kind="stable")]
        labels = seg_label[group]
        starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
        merged = np.bitwise_or.reduceat(bits[group], starts, axis=0)
        parts = [
            np.flatnonzero(np.unpackbits(row, count=n_pix)).astype(dtype) + dtype(int(c) * n_pix)
            for row, c in zip(merged, labels[starts], strict=True)
        ]
        items[int(seg_frame[group[0]])] = np.concatenate(parts)
    return items, n_el


def utility(items: Sequence[np.ndarray], n_elements: int, chosen: Sequence[int], i: int) -> int:
    """U(S, i) computed directly from its definition (used by tests and the report)."""
    covered = np.zeros(n_elements, dtype=bool)
    for s in chosen:
        covered[items[s]] = True
    return int(np.count_nonzero(~covered[items[i]]))


def new_concepts(items: Sequence[np.ndarray], n_pix: int, order: Sequence[int]) -> list[list[int]]:
    """For each pick in ``order``, the concepts it covers that no earlier pick covered."""
    seen: set[int] = set()
    out = []
    for i in order:
        cs = set(np.unique(items[i] // max(1, n_pix)).tolist()) if items[i].size else set()
        out.append(sorted(cs - seen))
        seen |= cs
    return out


def concept_masks(elements: np.ndarray, n_pix: int, hw: tuple[int, int]) -> dict[int, np.ndarray]:
    """Element ids back to ``{concept: bool (h, w) mask}``, concepts ascending (the report)."""
    out: dict[int, np.ndarray] = {}
    elements = np.asarray(elements, dtype=np.int64)
    for c in np.unique(elements // max(1, n_pix)).tolist():
        m = np.zeros(hw[0] * hw[1], dtype=bool)
        m[elements[elements // max(1, n_pix) == c] % max(1, n_pix)] = True
        out[int(c)] = m.reshape(hw)
    return out
