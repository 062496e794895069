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

if TYPE_CHECKING:
    from conmax3d.features.segments import SegmentTable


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
    terms = [Term("concepts", items, n_el, np.full(n_el, 1.0 / max(pool_total, 1.0)))]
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
        w = np.full(n_q, sharpness / max(pool_total * n_lv, 1.0))
        terms.append(Term("concept-sharpness", q_items, n_q, w))
    if spread > 0:
        from conmax3d.coverage.spread import appearance_descriptors, representation_elements

        rep, n_rep = representation_elements(appearance_descriptors(table.thumbs))
        terms.append(Term("appearance-spread", rep, n_rep, np.full(n_rep, spread / n_rep)))
    return terms


def combine_terms(terms: list[Term]) -> tuple[list[np.ndarray], int, np.ndarray]:
    """The terms as one weighted coverage instance (disjoint element ranges).

    The sum of coverage functions is a coverage function, so the greedy guarantee holds.
    """
    sizes = [t.n_elements for t in terms]
    offsets = np.cumsum([0, *sizes[:-1]])
    n = len(terms[0].items)
    combined = [
        np.concatenate([t.items[i] + off for t, off in zip(terms, offsets, strict=True)])
        for i in range(n)
    ]
    return combined, int(sum(sizes)), np.concatenate([t.weights for t in terms])
