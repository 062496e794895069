"""The HTML report: it is produced, parses, references only existing local files, and its
numbers are those of selection.json and the stored arrays."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from conmax3d.errors import InputError, UsageError
from conmax3d.explain import analysis as an
from conmax3d.explain import write_report
from conmax3d.explain.rundata import load_run


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def conmax_run(tmp_path, synthetic_run) -> Path:
    return synthetic_run(tmp_path / "run", n_frames=24, k=8)


def test_report_for_conmax3d_run(conmax_run, check_page):
    before = _sha(conmax_run / "selection.json")
    out = write_report(conmax_run)
    assert out == conmax_run / "report.html"
    assert _sha(conmax_run / "selection.json") == before  # the report only reads
    page = check_page(out)
    sel = json.loads((conmax_run / "selection.json").read_text())
    picks = sel["picks"]
    # Numbers of the summary.
    assert page.text_by_id["k"].strip() == str(sel["k"])
    assert page.text_by_id["n-concepts"].strip() == str(sel["stats"]["n_concepts"])
    assert page.text_by_id["outlier-fraction"].strip() == f"{sel['stats']['outlier_fraction']:.1%}"
    # The strip: pick order, indices and gains as written.
    cards = [a for t, a in page.tags if t == "figure" and "pick" in (a.get("class") or "")]
    assert [int(a["data-index"]) for a in cards] == [p["index"] for p in picks]
    assert [float(a["data-gain"]) for a in cards] == [p["gain"] for p in picks]
    assert [int(a["data-rank"]) for a in cards] == list(range(1, len(picks) + 1))
    gains_shown = re.findall(r"<b class='gain'>([\d,]+)</b>", out.read_text())
    assert gains_shown == [f"{int(p['gain']):,}" for p in picks]
    # The budget: coverage at k and the k of each level, from the written curve.
    curve = np.asarray(sel["curve"])
    assert page.text_by_id["coverage-at-k"] == f"{curve[sel['k'] - 1]:.1%}"
    lv = {float(a["data-level"]): None for t, a in page.tags if "data-level" in a}
    assert set(lv) == set(an.LEVELS)
    for level in an.LEVELS:
        kk = int(np.nonzero(curve >= level)[0][0]) + 1
        assert f"{level:.0%}</th><td class='lvl' data-level='{level}'>k = {kk}<" in out.read_text()
    # One explanation per pick, whose new pixels are the recorded gain.
    expl = [a for t, a in page.tags if t == "figure" and "explain" in (a.get("class") or "")]
    assert [int(a["data-index"]) for a in expl] == [p["index"] for p in picks]
    assert [int(a["data-new"]) for a in expl] == [int(p["gain"]) for p in picks]
    assert "stored bitmaps give a different gain" not in out.read_text()
    # Gallery rows and the outlier row, with the embedding histogram.
    rows = [int(a["data-concept"]) for t, a in page.tags if t == "tr" and "data-concept" in a]
    assert -1 in rows and len(rows) == sel["stats"]["n_concepts"] + 1
    for name in ("coverage.svg", "distances.svg", "outliers.jpg"):
        assert (conmax_run / "report" / name).is_file()


def test_difference_maps_equal_greedy_gains(conmax_run):
    run = load_run(conmax_run)
    diffs = an.pick_differences(run)
    gains = [p["gain"] for p in run.picks]
    assert [sum(int(m.sum()) for m in d.values()) for d in diffs] == [int(g) for g in gains]
    # The first pick covers all of its own concept masks.
    first = an.frame_concepts(run, run.pick_indices[0])
    assert {c: int(m.sum()) for c, m in diffs[0].items()} == {
        c: int(m.sum()) for c, m in first.items() if m.any()
    }
    # New concepts of each pick are the concepts no earlier pick showed.
    seen: set[int] = set()
    for p in run.picks:
        cs = set(an.frame_concepts(run, p["index"]))
        assert sorted(cs - seen) == p["new_concepts"]
        seen |= cs


def test_explain_extra_frames(conmax_run, check_page):
    run = load_run(conmax_run)
    chosen = set(run.pick_indices)
    other = next(i for i in range(run.n_frames) if i not in chosen)
    out = write_report(
        conmax_run, explain=[run.names[other], str(run.pick_indices[2])], max_explained=1
    )
    page = check_page(out)
    expl = {
        int(a["data-index"]): a
        for t, a in page.tags
        if t == "figure" and "explain" in (a.get("class") or "")
    }
    assert set(expl) == {run.pick_indices[0], run.pick_indices[2], other}
    assert "data-rank" not in expl[other]
    # A non-selected frame is compared against the whole selection.
    covered = an.covered_by(run, run.pick_indices)
    new = an.new_pixels(an.frame_concepts(run, other), covered)
    assert int(expl[other]["data-new"]) == sum(int(m.sum()) for m in new.values())
    assert (conmax_run / "report" / f"explain_{other:05d}.jpg").is_file()
    with pytest.raises(UsageError, match="explain"):
        write_report(conmax_run, explain=["no_such_frame.png"])
    with pytest.raises(UsageError, match="explain"):
        write_report(conmax_run, explain=[run.n_frames])
    with pytest.raises(UsageError, match="max_gallery"):
        write_report(conmax_run, max_gallery=-1)


def test_rewrite_drops_stale_figures(conmax_run, check_page):
    write_report(conmax_run, explain=[0, 1, 2, 3])
    n_first = len(list((conmax_run / "report").iterdir()))
    write_report(conmax_run, max_explained=0, max_strip=2)
    files = {p.name for p in (conmax_run / "report").iterdir()}
    assert len(files) < n_first
    assert not any(f.startswith("explain_") for f in files)
    assert sorted(f for f in files if f.startswith("strip_")) == [
        "strip_0001.jpg",
        "strip_0002.jpg",
    ]
    check_page(conmax_run / "report.html")


def test_fvs_run_shows_cameras_and_no_concepts(tmp_path, synthetic_run, check_page):
    run = synthetic_run(tmp_path / "fvs", n_frames=15, k=4, method="fvs")
    page = check_page(write_report(run))
    html = (run / "report.html").read_text()
    assert (run / "report" / "cameras.svg").is_file()
    assert "id='concepts'" not in html and "id='budget'" not in html
    sel = json.loads((run / "selection.json").read_text())
    cards = [int(a["data-index"]) for t, a in page.tags if "data-index" in a]
    assert cards == [p["index"] for p in sel["picks"]]


def test_fvs_without_centres_says_so(tmp_path, synthetic_run):
    run = synthetic_run(tmp_path / "fvs", n_frames=10, k=3, method="fvs")
    (run / "artifacts" / "fvs.npz").unlink()
    write_report(run)
    assert "stored no camera centres" in (run / "report.html").read_text()


def test_pcm_and_random_runs(tmp_path, synthetic_run, check_page):
    pcm = synthetic_run(tmp_path / "pcm", n_frames=12, k=4, method="pcm")
    html = write_report(pcm).read_text()
    assert "id='budget'" in html and "3D points" in html
    assert (pcm / "report" / "coverage.svg").is_file()
    rnd = synthetic_run(tmp_path / "rnd", n_frames=12, k=4, method="random")
    page = check_page(write_report(rnd))
    assert len([a for t, a in page.tags if t == "figure"]) == 4


def test_filled_picks_are_marked(tmp_path, synthetic_run):
    run = synthetic_run(tmp_path / "all", n_frames=12, k=12)
    sel = json.loads((run / "selection.json").read_text())
    n_filled = sum(p["filled"] for p in sel["picks"])
    assert n_filled > 0  # the scene is covered before every frame is picked
    html = write_report(run).read_text()
    assert html.count("<span class='badge'>fill rule</span>") == n_filled
    assert "fill rule" in html and "data-verdict='wasteful'" in html


def test_bad_run_folders(tmp_path, conmax_run):
    with pytest.raises(InputError, match=r"no selection\.json"):
        write_report(tmp_path / "empty")
    doc = json.loads((conmax_run / "selection.json").read_text())
    doc["schema_version"] = 99
    (conmax_run / "selection.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="schema_version"):
        write_report(conmax_run)


@pytest.mark.slow  # about 35 s on an idle 2-core CPU, several times that under load
def test_thousand_frame_report_stays_small(tmp_path, synthetic_run, check_page):
    run = synthetic_run(tmp_path / "big", n_frames=1000, k=400, emb_dim=16)
    out = write_report(run)
    size = out.stat().st_size + sum(p.stat().st_size for p in (run / "report").iterdir())
    assert size < 20e6, f"report is {size / 1e6:.1f} MB"
    page = check_page(out)
    n_expl = sum(1 for t, a in page.tags if t == "figure" and "explain" in (a.get("class") or ""))
    assert n_expl == 40  # max_explained default caps the figures
    rows = [a for t, a in page.tags if t == "tr" and "data-concept" in a]
    assert len(rows) <= 31
    cards = [a for t, a in page.tags if t == "figure" and "pick" in (a.get("class") or "")]
    assert len(cards) == 300  # max_strip default
    assert "The first 300 of 400 picks are shown" in out.read_text()


def test_each_pick_is_decoded_once_per_report(conmax_run, monkeypatch):
    from conmax3d.explain import figures as fg

    decoded: list[str] = []
    real = fg.read_image

    def counting(path):
        decoded.append(str(path))
        return real(path)

    monkeypatch.setattr(fg, "read_image", counting)
    write_report(conmax_run)
    assert decoded and len(decoded) == len(set(decoded))  # no frame decoded twice


def test_budget_advice_follows_k_auto(tmp_path, synthetic_run):
    """The k the report recommends is the one ``-k auto`` chooses on the run's curve."""
    from conmax3d.coverage.views import auto_k
    from conmax3d.explain.rundata import load_run

    run_dir = synthetic_run(tmp_path / "r", n_frames=12, k=8)
    run = load_run(run_dir)
    curve = run.view_curve if run.view_curve is not None else run.curve
    expected = auto_k(curve, k_max=run.pool_size).k
    html = write_report(run_dir).read_text()
    verdict = html.split("id='verdict'", 1)[1].split("</div>", 1)[0]
    assert f"-k auto chooses k = {expected} (" in verdict
