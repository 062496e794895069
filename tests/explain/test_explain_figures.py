"""Exact small cases for the report's figure helpers (conmax3d/explain/figures.py)."""

from __future__ import annotations

import numpy as np

from conmax3d.explain.figures import (
    OUTLIER_RGB,
    coverage_curve,
    label_rgb,
    read_image,
    resize,
    save_jpeg,
)


def test_resize_keeps_the_aspect_unless_told():
    img = np.zeros((40, 80, 3), np.uint8)
    assert resize(img, 20).shape == (10, 20, 3)
    assert resize(img, 20, 30).shape == (30, 20, 3)
    labels = np.array([[0, 1], [2, 3]], np.uint8)
    up = resize(labels, 4, 4, nearest=True)
    assert set(np.unique(up).tolist()) == {0, 1, 2, 3}  # nearest invents no value


def test_label_rgb_colours_outliers_and_empty_cells():
    labels = np.array([[0, -1], [-2, 0]])
    rgb = label_rgb(labels, empty=(1.0, 1.0, 1.0))
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert (rgb[1, 0] == 255).all()  # -2: the empty colour
    assert (rgb[0, 1] == np.round(np.asarray(OUTLIER_RGB) * 255)).all()
    assert (rgb[0, 0] == rgb[1, 1]).all() and not (rgb[0, 0] == rgb[0, 1]).all()


def test_save_jpeg_fits_the_box_and_reads_back(tmp_path):
    img = np.full((100, 300, 3), 200, np.uint8)
    out = tmp_path / "sub" / "a.jpg"
    save_jpeg(img, out, box=(60, 60))
    back = read_image(out)
    assert back.shape == (20, 60, 3)  # scaled to fit 60 x 60, aspect kept
    assert np.abs(back.astype(int) - 200).max() <= 3


def test_coverage_curve_writes_an_svg_without_matplotlib(tmp_path, monkeypatch):
    import sys
    import xml.etree.ElementTree as ET

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # importing it would fail
    curve = np.minimum(1.0, np.arange(1, 21) / 12.0)
    out = tmp_path / "curve.svg"
    coverage_curve(out, curve, 5, ylabel="covered", picks_coverage=[0.1, 0.2], title="t")
    root = ET.fromstring(out.read_text())
    assert root.tag.endswith("svg")
    text = " ".join(t.text or "" for t in root.iter() if t.tag.endswith("text"))
    # the chosen k, the levels the curve reaches and the picks' own coverage are named
    assert "chosen k = 5: 41.7%" in text and "90% at k=11" in text and "99% at k=12" in text
    assert "coverage of the actual picks" in text and "100%" in text


def test_nice_ticks():
    from conmax3d.explain.svgplot import nice_ticks

    assert nice_ticks(0, 1.03, 6) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert nice_ticks(0, 20.5, 8, integer=True) == [0, 5, 10, 15, 20]
    assert nice_ticks(0.3, 0.3) == [0.3]
