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


def test_a_run_with_named_terms_says_its_curve_follows_the_pick_order(tmp_path, synthetic_run):
    import html
    import json

    out = synthetic_run(tmp_path / "run", n_frames=12, k=4)
    doc = json.loads((out / "selection.json").read_text())
    plain = load_run(out)
    assert plain.terms == []
    # What the default (``conmax3d``: concepts + viewpoint) writes for each pick.
    doc["method"] = "conmax3d"
    for p in doc["picks"]:
        p.update(score=0.5, term="viewpoint", term_gains={"concepts": 0.1, "viewpoint": 0.4})
    (out / "selection.json").write_text(json.dumps(doc))
    run = load_run(out)
    assert run.terms == ["concepts", "viewpoint"]
    assert run.conmax3d is not None  # the artifacts are found under the file's own name
    texts = {}
    for name, r in (("plain", plain), ("terms", run)):
        fig_dir = tmp_path / name
        fig_dir.mkdir()
        page = Page(r, fig_dir)
        page.curve()
        page.strip(10)
        texts[name] = html.unescape("".join(page.parts))
    assert "best k frames found greedily" in texts["plain"]
    assert "selector's pick order" not in texts["plain"] and "won by" not in texts["plain"]
    assert "along the selector's pick order" in texts["terms"]
    assert "concepts and viewpoint terms" in texts["terms"]
    assert "best k frames found greedily" not in texts["terms"]
    assert texts["terms"].count("won by the <b>viewpoint</b> term") == 4
