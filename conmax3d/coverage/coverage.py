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


def concept_elements(
    seg_frame: np.ndarray, seg_label: np.ndarray, bitmaps: np.ndarray, n_frames: int
) -> tuple[list[np.ndarray], int]:
    """Element ids each frame covers.

    Args:
        seg_frame: ``(S,)`` frame of each segment.
        seg_label: ``(S,)`` concept of each segment (``-1``: outlier, ignored).
        bitmaps: ``bool (S, h, w)`` segment masks at the bitmap resolution.
        n_frames: Number of frames.

    Returns:
        ``(items, n_elements)``: ``items[i]`` the sorted unique element ids of frame ``i``.
    """
    n_pix = int(np.prod(bitmaps.shape[1:])) if bitmaps.ndim == 3 else 0
    n_concepts = int(seg_label.max()) + 1 if seg_label.size else 0
    flat = bitmaps.reshape(bitmaps.shape[0], -1) if bitmaps.size else bitmaps
    per_frame: list[list[np.ndarray]] = [[] for _ in range(n_frames)]
    for j in np.nonzero(seg_label >= 0)[0]:
        per_frame[int(seg_frame[j])].append(
            int(seg_label[j]) * n_pix + np.flatnonzero(flat[j]).astype(np.int64)
        )
    items = [np.unique(np.concatenate(p)) if p else np.zeros(0, np.int64) for p in per_frame]
    return items, max(1, n_concepts * n_pix)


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
