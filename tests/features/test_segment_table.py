"""The segment table's assembly: frame order, growth, packed bitmaps."""

import numpy as np
import pytest

from conmax3d.features.segment_table import TableBuilder, pack_bitmaps


def frame_result(rng, m, hw, dims=5):
    bm = rng.random((m, *hw)) < 0.5
    return {
        "area": rng.integers(1, 100, m).astype(np.int32),
        "bbox": rng.integers(0, 50, (m, 4)).astype(np.int32),
        "bits": pack_bitmaps(bm),
        "embeddings": rng.random((m, dims)).astype(np.float32),
        "thumb": (rng.random((*hw, 3)) * 255).astype(np.uint8),
    }


@pytest.mark.parametrize("seed", range(5))
def test_builder_in_any_arrival_order_equals_concatenation(seed):
    rng = np.random.default_rng(seed)
    n, hw = 30, (3, 7)
    # few segments first, then many (the capacity grows), and frames with none
    counts = [1, 0, 2, *rng.integers(0, 9, n - 3).tolist()]
    results = [frame_result(rng, int(m), hw) for m in counts]
    b = TableBuilder(n, hw)
    for i in rng.permutation(n):
        b.add(int(i), results[int(i)])
    t = b.finish()
    assert t.frame.tolist() == np.repeat(np.arange(n), counts).tolist()
    for name in ("area", "bbox", "bits", "embeddings"):
        ref = np.concatenate([r[name] for r in results if r["area"].size])
        assert getattr(t, name).dtype == ref.dtype
        assert np.array_equal(getattr(t, name), ref), name
    assert np.array_equal(t.thumbs, np.stack([r["thumb"] for r in results]))
    assert t.bitmaps().shape == (len(t), *hw) and t.n_pix == 21


def test_builder_without_segments_and_with_a_missing_frame():
    rng = np.random.default_rng(0)
    b = TableBuilder(2, (2, 2))
    b.add(0, frame_result(rng, 0, (2, 2)))
    with pytest.raises(RuntimeError, match="missing"):
        b.finish()
    b.add(1, frame_result(rng, 0, (2, 2)))
    t = b.finish()
    assert len(t) == 0 and t.bits.shape == (0, 1) and t.embeddings.shape == (0, 1)


def test_pack_no_mask():
    assert pack_bitmaps(np.zeros((0, 3, 5), bool)).shape == (0, 2)


@pytest.mark.parametrize(
    ("shape", "hw"), [((5, 378, 504), (94, 126)), ((3, 37, 50), (9, 5)), ((2, 600, 20), (2, 1))]
)
def test_downsample_masks_matches_the_cell_mean(shape, hw):
    from conmax3d.features.segment_table import downsample_masks

    rng = np.random.default_rng(shape[1])
    masks = rng.random(shape) < rng.random((shape[0], 1, 1))
    n, big_h, big_w = shape
    sy, sx = big_h // hw[0], big_w // hw[1]  # sy = 300 > 255: the wide accumulator
    ref = masks[:, : hw[0] * sy, : hw[1] * sx].reshape(n, hw[0], sy, hw[1], sx).mean(axis=(2, 4))
    np.testing.assert_array_equal(downsample_masks(masks, hw), ref >= 0.5)
