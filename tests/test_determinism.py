"""Stable sorts inside scikit-image and scikit-learn: the same output on every CPU."""

import numpy as np
import pytest

from conmax3d.determinism import stable_argsort, stable_order


@pytest.mark.parametrize(
    "a",
    [
        np.random.default_rng(0).random(5000),
        np.random.default_rng(1).integers(0, 7, 5000).astype(np.float64),
        np.random.default_rng(2).integers(0, 3, 1000),
        np.array([np.nan, 1.0, np.nan, 0.0, 1.0, -0.0, 0.0, np.inf, np.nan]),
        np.array([3.0, 3.0, 3.0]),
        np.array([2.0]),
        np.zeros(0),
    ],
)
def test_stable_order_is_numpys_stable_sort(a):
    assert stable_order(a.copy()).tolist() == np.argsort(a, kind="stable").tolist()


def test_stable_order_does_not_change_with_the_tie_order(ties_reversed, monkeypatch):
    a = np.random.default_rng(4).integers(0, 20, 3000).astype(np.float32)
    expected = stable_order(a)
    monkeypatch.setattr(np, "argsort", ties_reversed)
    assert stable_order(a).tolist() == expected.tolist()


def two_flat_colours() -> np.ndarray:
    """Flat colours whose straight boundaries give runs of equal edge weights."""
    img = np.zeros((60, 80, 3), np.uint8)
    img[:, 40:] = (200, 40, 40)
    img[20:45, 10:70] = (40, 180, 60)
    img[5:15, 5:75:6] = (250, 250, 250)
    return img


def test_felzenszwalb_regions_do_not_depend_on_the_tie_order(ties_reversed, monkeypatch):
    from skimage.segmentation import felzenszwalb

    from conmax3d.features.segmenters import FelzenszwalbSegmenter

    img = two_flat_colours()
    seg = FelzenszwalbSegmenter(scale=50.0, sigma=0.8, min_size_frac=0.004)
    ours = seg.segment(img)
    real = np.argsort

    def ties_first_first(a, axis=-1, kind=None, order=None, **kw):
        return real(a, axis=axis, kind=kind or "stable", order=order, **kw)

    # The library's regions follow the tie order: compared between two orders set here,
    # not against this CPU's default sort, which may order ties either way (an AMD EPYC's
    # numpy orders this image's ties as ties_reversed does).
    raw = {}
    for name, argsort in (("first", ties_first_first), ("reversed", ties_reversed)):
        monkeypatch.setattr(np, "argsort", argsort)
        raw[name] = felzenszwalb(img, scale=50.0, sigma=0.8, min_size=19, channel_axis=-1)
        assert (seg.segment(img) == ours).all(), name
    assert (raw["first"] != raw["reversed"]).any()


def test_the_swap_is_scoped_and_restored_after_an_error():
    import sklearn.cluster._hdbscan.hdbscan as module

    with stable_argsort(module.__name__) as replaced:
        assert replaced and module.np is not np
        assert module.np.argsort(np.array([1.0, 0.0, 1.0])).tolist() == [1, 0, 2]
        assert module.np.zeros is np.zeros
        with stable_argsort(module.__name__):  # nested: still restored to numpy
            pass
    assert module.np is np
    with pytest.raises(RuntimeError), stable_argsort(module.__name__):
        raise RuntimeError
    assert module.np is np


def test_a_module_it_cannot_patch_runs_unchanged():
    with stable_argsort("conmax3d.no_such_module") as replaced:
        assert not replaced
    with stable_argsort("json") as replaced:  # no numpy inside
        assert not replaced
