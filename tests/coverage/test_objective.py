"""The objective's terms summed into one coverage instance (conmax3d.coverage.objective)."""

from __future__ import annotations

import numpy as np

from conmax3d.coverage.objective import Term, _uniform, combine_terms, term_gains
from conmax3d.selectors.greedy import greedy_lazy, greedy_naive


def _terms() -> list[Term]:
    a = [np.array([0, 1, 2], np.int32), np.array([2, 3], np.int32), np.array([4], np.int32)]
    b = [np.array([0], np.int32), np.array([0, 1], np.int32), np.array([1], np.int32)]
    return [
        Term("concepts", a, 5, _uniform(5, 0.2)),
        Term("viewpoint", b, 2, np.array([0.5, 0.25])),
    ]


def test_combined_ids_are_offset_per_term_and_keep_their_width():
    combined, n, w = combine_terms(_terms())
    assert n == 7
    assert [c.tolist() for c in combined] == [[0, 1, 2, 5], [2, 3, 5, 6], [4, 6]]
    # int32 ids stay int32 (an int64 offset doubled them: 188 MB more at 5,400 frames).
    assert all(c.dtype == np.int32 for c in combined)
    np.testing.assert_allclose(w, [0.2] * 5 + [0.5, 0.25])


def test_uniform_weights_are_a_read_only_view_of_one_value():
    w = _uniform(10**9, 0.5)
    assert w.shape == (10**9,) and w.strides == (0,) and not w.flags.writeable
    assert float(w[np.array([3, 10**9 - 1])].sum()) == 1.0


def test_the_greedy_on_the_combined_terms_matches_the_naive_one_and_the_term_gains():
    terms = _terms()
    combined, n, w = combine_terms(terms)
    lazy = greedy_lazy(combined, n, 3, weights=w)
    naive = greedy_naive(combined, n, 3, weights=w)
    assert [(s.item, s.gain) for s in lazy] == [(s.item, s.gain) for s in naive]
    rows = term_gains(terms, [s.item for s in lazy])
    for step, row in zip(lazy, rows, strict=True):
        assert abs(sum(row.values()) - step.gain) < 1e-12


def test_unit_weights_count_elements_without_an_array_of_ones():
    items = [np.array([0, 1, 2]), np.array([2, 3]), np.array([3, 4, 5, 6])]
    steps = greedy_lazy(items, 7, 3)
    assert [(s.item, s.gain) for s in steps] == [(2, 4.0), (0, 3.0)]
    assert [(s.item, s.gain) for s in greedy_naive(items, 7, 3)] == [(2, 4.0), (0, 3.0)]
