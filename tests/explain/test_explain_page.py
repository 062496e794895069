"""The report page's general sections, section by section (conmax3d/explain/page.py)."""

from __future__ import annotations

from conmax3d.explain.page import Page
from conmax3d.explain.rundata import load_run


def test_sections_build_the_page_and_its_nav(tmp_path, synthetic_run):
    run = load_run(synthetic_run(tmp_path / "fvs", n_frames=12, k=4, method="fvs"))
    fig_dir = tmp_path / "figs"
    fig_dir.mkdir()
    page = Page(run, fig_dir)
    assert page.nav() == "" and page.rel("a.png").endswith("/a.png")
    page.summary()
    n_summary = len(page.parts)
    assert n_summary >= 1 and "<b>fvs</b>" in "".join(page.parts)
    page.cameras()  # fvs runs carry camera centres: a top view
    assert len(page.parts) > n_summary and any(fig_dir.iterdir())
    html = page.html()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert "4 of 12 frames" in html and "<nav>" in html
    assert page.frame_image(run.picks[0]["index"]) is not None  # read from images/
