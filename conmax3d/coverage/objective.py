"""The objective as named coverage terms: the concept term, its levers, and their sum.

Every term is a weighted coverage instance over frames (items indexed by frame) whose
weights score the whole frame set at the term's weight, so terms can be compared, summed
into one instance for the greedy engine (:func:`combine_terms`), and reported per pick
(:func:`term_gains`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from conmax3d.coverage.coverage import element_dtype

if TYPE_CHECKING:
    from conmax3d.features.segment_table import SegmentTable


@dataclass
class Term:
    """One named coverage term of the objective, its element weights already scaled."""

    name: str
    items: list[np.ndarray]
    n_elements: int
    weights: np.ndarray


def term_gains(terms: list[Term], order: list[int]) -> list[dict[str, float]]:
    """Each pick's weighted gain in every term, in pick order (what each term gave it)."""
    covered = [np.zeros(t.n_elements, dtype=bool) for t in terms]
    out = []
    for i in order:
        row = {}
        for t, cov in zip(terms, covered, strict=True):
            a = t.items[i]
            row[t.name] = float(t.weights[a[~cov[a]]].sum())
            cov[a] = True
        out.append(row)
    return out


def concept_terms(
    table: SegmentTable,
    items: list[np.ndarray],
    n_el: int,
    pool_total: float,
    *,
    spread: float,
    sharpness: float,
) -> list[Term]:
    """Concept coverage and the weighted concept levers, each normalised to 1 (times its
    weight) for the whole frame set."""
    n_pix = table.n_pix
    terms = [Term("concepts", items, n_el, _uniform(n_el, 1.0 / max(pool_total, 1.0)))]
    if sharpness > 0:
        from conmax3d.coverage.quality import (
            SHARPNESS_QUANTILES,
            local_sharpness,
            quality_elements,
            sharpness_levels,
        )

        n_lv = len(SHARPNESS_QUANTILES)
        levels = sharpness_levels(local_sharpness(table.thumbs))
        q_items, n_q = quality_elements(items, n_el, n_pix, levels, n_lv)
        w = _uniform(n_q, sharpness / max(pool_total * n_lv, 1.0))
        terms.append(Term("concept-sharpness", q_items, n_q, w))
    if spread > 0:
        from conmax3d.coverage.spread import appearance_descriptors, representation_elements

        rep, n_rep = representation_elements(appearance_descriptors(table.thumbs))
        terms.append(Term("appearance-spread", rep, n_rep, _uniform(n_rep, spread / n_rep)))
    return terms


def _uniform(n: int, value: float) -> np.ndarray:
    """``n`` equal float64 weights as a read-only view of one value: the concept term has
    one element per (concept, cell), 143 MB as a full array at 5,400 frames."""
    return np.broadcast_to(np.float64(value), (n,))


def combine_terms(terms: list[Term]) -> tuple[list[np.ndarray], int, np.ndarray]:
    """The terms as one weighted coverage instance (disjoint element ranges).

    The sum of coverage functions is a coverage function, so the greedy guarantee holds.
    """
    sizes = [t.n_elements for t in terms]
    dtype = element_dtype(int(sum(sizes)))
    offsets = [dtype(o) for o in np.cumsum([0, *sizes[:-1]])]
    n = len(terms[0].items)
    # Offsets of the ids' own width: an int64 offset would double every id array.
    combined = [
        np.concatenate(
            [
                t.items[i].astype(dtype, copy=False) + off
                for t, off in zip(terms, offsets, strict=True)
            ]
        )
        for i in range(n)
    ]
    return combined, int(sum(sizes)), np.concatenate([t.weights for t in terms])
