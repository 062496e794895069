"""The report of a real ConMax3D run (LLFF fern, k=5), and a headless-Chromium screenshot."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conmax3d.explain import analysis as an
from conmax3d.explain import write_report
from conmax3d.explain.rundata import CONMAX3D_KEYS, load_run

REPO = Path(__file__).resolve().parents[2]

_SCHEMA = {  # docs/selection-schema.md, artifacts/conmax3d.npz
    "frame_hw": (np.integer, 1),
    "bitmap_hw": (np.integer, 1),
    "seg_frame": (np.int32, 1),
    "seg_label": (np.int32, 1),
    "seg_area": (np.int32, 1),
    "seg_bbox": (np.int32, 2),
    "seg_bitmap": (np.uint8, 2),
    "embeddings": (np.float16, 2),
    "reduced": (np.float32, 2),
    "thumbs": (np.uint8, 4),
    "curve_order": (np.int32, 1),
    "curve": (np.float64, 1),
}


@pytest.fixture(scope="module")
def fern_run(tmp_path_factory, data_dir) -> Path:
    import torch

    import conmax3d

    torch.set_num_threads(1)
    scene = data_dir / "nerf_llff_data" / "fern"
    if not scene.is_dir():
        pytest.skip(f"{scene} not found")
    root = tmp_path_factory.mktemp("fern")
    sel = conmax3d.select(scene, k=5, cache_dir=root / "cache")
    return sel.save(root / "run")


def test_fern_artifacts_follow_schema(fern_run):
    sel = json.loads((fern_run / "selection.json").read_text())
    assert sel["schema_version"] == 1 and sel["method"] == "conmax3d" and sel["k"] == 5
    z = load_run(fern_run).conmax3d
    assert z is not None
    for key, (dtype, ndim) in _SCHEMA.items():
        assert np.issubdtype(z[key].dtype, dtype) and z[key].ndim == ndim, key
    h, w = (int(v) for v in z["bitmap_hw"])
    s = len(z["seg_frame"])
    assert z["seg_bitmap"].shape == (s, (h * w + 7) // 8)
    assert z["thumbs"].shape == (sel["input"]["n_frames"], h, w, 3)
    assert z["seg_label"].min() >= -1 and z["seg_label"].max() == sel["stats"]["n_concepts"] - 1
    np.testing.assert_allclose(z["curve"], sel["curve"])
    assert set(CONMAX3D_KEYS) <= set(z)


def test_fern_report(fern_run, check_page):
    out = write_report(fern_run, explain=["image000.png"])
    page = check_page(out)
    run = load_run(fern_run)
    cards = [a for t, a in page.tags if t == "figure" and "pick" in (a.get("class") or "")]
    assert [int(a["data-index"]) for a in cards] == run.pick_indices
    assert page.text_by_id["n-concepts"].strip() == str(run.selection["stats"]["n_concepts"])
    # The difference maps rebuilt from the stored bitmaps give the selector's gains.
    expl = {
        int(a["data-index"]): int(a["data-new"])
        for t, a in page.tags
        if t == "figure" and "explain" in (a.get("class") or "")
    }
    assert [expl[i] for i in run.pick_indices] == [int(p["gain"]) for p in run.picks]
    assert 0 in expl or 0 in run.pick_indices
    # The coverage curve is monotone and complete when every frame is picked.
    full = an.full_curve(run.curve, run.n_frames)
    assert np.all(np.diff(full) >= -1e-12) and full[-1] == pytest.approx(1.0)
    cov = [p["coverage"] for p in run.picks]
    np.testing.assert_allclose(cov, full[: len(cov)])
    size = out.stat().st_size + sum(p.stat().st_size for p in (fern_run / "report").iterdir())
    assert size < 5e6


def _browser() -> str:
    browser = next(
        (b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
    )
    if browser is None:
        pytest.skip("chromium not installed (apt-get install -y chromium; .ci/run installs it)")
    return browser


# Appended to a copy of the report (the report itself carries no script): once the page has
# loaded, it lists every image that did not decode.
_RENDER_CHECK = """<script>
window.addEventListener('load', () => {
  const bad = [];
  for (const im of document.images) {
    if (!im.complete || im.naturalWidth === 0) bad.push(im.getAttribute('src'));
  }
  const pre = document.createElement('pre');
  pre.id = 'render-check';
  pre.textContent = JSON.stringify({n: document.images.length, bad: bad});
  document.body.appendChild(pre);
});
</script>"""


def _rendered_images(browser: str, report: Path, tmp_path: Path) -> dict:
    """``{"n": images on the page, "bad": sources that did not render}`` in real Chromium."""
    page = report.with_name("render_check.html")
    page.write_text(report.read_text().replace("</body>", _RENDER_CHECK + "</body>"))
    try:
        dom = subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
             "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
            check=True, timeout=120, capture_output=True, text=True,
        ).stdout  # fmt: skip
    finally:
        page.unlink()
    found = re.search(r'<pre id="render-check">([^<]*)</pre>', dom)
    assert found, "the page did not finish loading in chromium"
    return json.loads(html.unescape(found.group(1)))


def test_every_figure_renders(fern_run, tmp_path):
    browser = _browser()
    out = write_report(fern_run, explain=["image000.png"])
    result = _rendered_images(browser, out, tmp_path)
    n_figures = out.read_text().count("<img ")
    assert result["n"] == n_figures and n_figures >= 10, result
    assert result["bad"] == [], f"figures that did not render: {result['bad']}"
    # The check itself sees a broken figure.
    broken = fern_run / "report" / "coverage.svg"
    kept = broken.read_bytes()
    broken.write_text("<svg")
    try:
        assert _rendered_images(browser, out, tmp_path)["bad"] == ["report/coverage.svg"]
    finally:
        broken.write_bytes(kept)


@pytest.mark.slow
def test_screenshot(fern_run, tmp_path):
    _browser()
    from PIL import Image

    write_report(fern_run)
    png = tmp_path / "report.png"
    subprocess.run(
        [str(REPO / "scripts" / "screenshot_report.sh"), str(fern_run), str(png), "1280", "3000"],
        check=True,
        timeout=120,
        capture_output=True,
    )
    with Image.open(png) as im:
        arr = np.asarray(im.convert("RGB"))
    assert arr.shape[:2] == (3000, 1280)
    # A rendered page, not a blank or error page: images make many distinct colours.
    assert len(np.unique(arr.reshape(-1, 3)[::7], axis=0)) > 2000
