"""The report page: its general sections (summary, budget, strip, cameras) and the shell.

A :class:`Page` holds the run, the figure folder and the HTML of the sections added so far;
the ConMax3D sections live in :mod:`conmax3d.explain.concept_sections`.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from conmax3d.coverage.views import AutoK, auto_k
from conmax3d.explain import analysis as an
from conmax3d.explain import figures as fg
from conmax3d.explain.htmlparts import CSS, FIG_DIR, chip, esc, kv, num, short
from conmax3d.explain.rundata import RunData

#: Per objective unit: what the coverage curve counts, and the unit of a pick's gain.
UNIT_TEXT = {
    "concept-pixels": (
        "concept-pixels: for every concept, the pixels (at the coverage bitmap "
        "resolution) where some selected frame shows that concept",
        "concept-pixels",
    ),
    "3D points": ("3D points (of the SfM model) seen by the selected frames", "new 3D points"),
}

log = logging.getLogger(__name__)


#: Long side of the frames the figures are drawn from (the largest panel is 320 px).
FRAME_SIDE = 640


class Page:
    """Accumulates the sections and writes the figures of one report."""

    def __init__(self, run: RunData, fig_dir: Path) -> None:
        self.run = run
        self.fig_dir = fig_dir
        self.parts: list[str] = []
        self._images: dict[int, np.ndarray | None] = {}

    def rel(self, name: str) -> str:
        return f"{FIG_DIR}/{name}"

    def frame_image(self, index: int) -> np.ndarray | None:
        """Frame ``index`` for the figures, at most :data:`FRAME_SIDE` px on its long side.

        Decoded once per report: the strip and the explanations show the same picks, and
        a user's originals may be 4K photos, so what is kept is the reduced copy.
        """
        if index not in self._images:
            self._images[index] = self._read_frame(index)
        return self._images[index]

    def _read_frame(self, index: int) -> np.ndarray | None:
        path = self.run.image_path(index)
        img = None
        if path is not None:
            try:
                img = fg.read_image(path)
            except OSError as exc:
                log.warning("cannot read %s: %s", path, exc)
        if img is None:
            return self.run.thumb(index)
        return fg.fit(img, (FRAME_SIDE, FRAME_SIDE), shrink_only=True)

    # ------------------------------------------------------------------ sections

    def summary(self) -> None:
        sel, run = self.run.selection, self.run
        inp = sel.get("input") or {}
        size = inp.get("size")
        params = dict(sel.get("params") or {})
        seed = params.pop("seed", None)
        stats = dict(sel.get("stats") or {})
        rows = [
            (
                "input",
                f"{esc(inp.get('path', '?'))} <span class='sub'>({esc(inp.get('kind', '?'))}"
                f", {num(run.n_frames)} frames"
                + (f", working size {size[0]}&times;{size[1]}" if size else "")
                + ")</span>",
            ),
            (
                "candidate pool",
                "all frames" if sel.get("pool") is None else f"{len(sel['pool'])} frames",
            ),
            ("method", f"<b>{esc(run.method)}</b>"),
            (
                "k",
                f'<span id="k">{num(sel.get("k", len(run.picks)))}</span>'
                + (
                    f" (asked for {num(sel.get('k_requested'))})"
                    if sel.get("k_requested") not in (None, sel.get("k"))
                    else ""
                ),
            ),
            ("parameters", ", ".join(f"{esc(k)}={esc(v)}" for k, v in params.items()) or "-"),
            ("seed", num(seed)),
        ]
        srows = []
        if "n_concepts" in stats:
            srows.append(("concepts", f'<span id="n-concepts">{num(stats["n_concepts"])}</span>'))
        if "outlier_fraction" in stats:
            of = stats["outlier_fraction"]
            srows.append(
                (
                    "outlier fraction",
                    f'<span id="outlier-fraction">{of:.1%}</span> of segments fit no concept'
                    if isinstance(of, int | float)
                    else esc(of),
                )
            )
        for key, val in stats.items():
            if key in ("n_concepts", "outlier_fraction"):
                continue
            label = (key[2:] if key.startswith("n_") else key).replace("_", " ")
            if isinstance(val, float) and ("coverage" in key or "fraction" in key):
                srows.append((label, f"{val:.1%}"))
            else:
                srows.append((label, short(val)))
        timings = dict(sel.get("timings") or {})
        total = timings.pop("total", None)
        trows = [
            (k, f"{v:.2f} s" if isinstance(v, int | float) else esc(v)) for k, v in timings.items()
        ]
        if total is not None:
            trows.append(("total", f"<b>{total:.2f} s</b>"))
        self.parts.append(
            "<h2 id='summary'>Summary</h2><div class='cols'><div class='wide'><h3>Run</h3>"
            + kv(rows)
            + "</div>"
            + (f"<div><h3>Selector statistics</h3>{kv(srows)}</div>" if srows else "")
            + (f"<div><h3>Time per stage</h3>{kv(trows)}</div>" if trows else "")
            + "</div>"
        )
        warns = list(sel.get("warnings") or [])
        for w in warns:
            self.parts.append(f"<div class='warn'>{esc(w)}</div>")

    def curve(self) -> None:
        run = self.run
        curve = run.curve
        if curve is None or curve.size == 0:
            return
        k = len(run.picks)
        n = max(run.pool_size, curve.size, k)
        full = an.full_curve(curve, n)
        quantity = run.objective_unit or "objective"
        pts = (run.selection.get("stats") or {}).get("pool_points")
        of = f"{int(pts):,}" if isinstance(pts, int | float) else "all"
        ylabel = f"covered {quantity} (fraction of {of})"
        n_filled = sum(bool(p.get("filled")) for p in run.picks)
        view = run.view_curve
        auto = run.selection.get("k_auto")
        rule = _auto_rule(view if view is not None else curve, view is not None, n, auto)
        if view is not None:
            # The concept curve collapses with the concepts (two concepts: 99% at k = 2),
            # so the verdict reads the view coverage, which does not depend on them.
            adv = an.budget_advice(view, k, n_filled=n_filled, quantity=an.VIEW_QUANTITY, auto=rule)
            k99 = an.k_for_level(curve, 0.99)
            adv_text = adv.text + (
                f" (The {quantity} curve below reaches 99% at k = {k99}: it saturates as soon "
                f"as every concept is seen, so with few concepts it is no budget guide.)"
                if k99 is not None
                else ""
            )
        else:
            adv = an.budget_advice(curve, k, n_filled=n_filled, quantity=quantity, auto=rule)
            adv_text = adv.text
        # With several terms the picks follow their sum, so this curve is not the steepest.
        how, label = (
            (
                "along the selector's pick order (each pick is the frame that gains the most "
                f"in its whole objective, the weighted sum of the {' and '.join(run.terms)} "
                "terms; past the picks, the frame that covers the most still uncovered)",
                "coverage along the pick order",
            )
            if run.terms
            else (
                "for the best k frames found greedily (each step adds the frame that covers "
                "the most that is still uncovered)",
                "greedy coverage (best k frames for each k)",
            )
        )
        fg.coverage_curve(
            self.fig_dir / "coverage.svg",
            full,
            k,
            ylabel=ylabel,
            picks_coverage=[p.get("coverage") for p in run.picks],
            title=f"How much of the scene k frames cover ({run.method})",
            label=label,
        )
        levels = "".join(
            f"<tr><th>{lv:.0%}</th><td class='lvl' data-level='{lv}'>"
            f"{'k = ' + str(kk) if kk else 'not reached'}</td></tr>"
            for lv, kk in adv.levels.items()
        )
        what = UNIT_TEXT.get(quantity, (quantity, ""))[0]
        self.parts.append(
            "<h2 id='budget'>Is k right? The coverage curve</h2>"
            f"<div class='verdict v-{adv.verdict}' id='verdict' data-verdict='{adv.verdict}'>"
            f"{esc(adv_text)}</div>"
            f"<div class='cols'><figure class='fig' style='flex:1 1 700px'>"
            f"<img src='{self.rel('coverage.svg')}' alt='coverage curve'>"
            f"<figcaption>Covered {esc(what)}, as a fraction of what all "
            f"{num(run.pool_size)} candidate frames together cover, {esc(how)}. The red line "
            "is the chosen k; where the curve flattens, more frames add little. Coverage "
            "reaches 100% once every frame's content is covered.</figcaption>"
            f"</figure><table class='kv' style='margin-top:12px'><tr><th>coverage</th>"
            f"<th>frames needed ({'view coverage' if view is not None else 'curve'})</th></tr>"
            f"{levels}<tr><th>at chosen k</th><td id='coverage-at-k'>{adv.coverage:.1%}</td>"
            "</tr></table></div>"
        )

    def strip(self, max_strip: int) -> None:
        run = self.run
        picks = run.picks
        unit = UNIT_TEXT.get(run.objective_unit or "", ("", ""))[1]
        cards = []
        for rank, p in enumerate(picks[:max_strip], start=1):  # position, whatever "rank" base
            idx = int(p["index"])
            img = self.frame_image(idx)
            name = f"strip_{rank:04d}.jpg"
            if img is not None:
                fg.save_jpeg(img, self.fig_dir / name, box=(300, 225))
                pic = f"<img src='{self.rel(name)}' alt='{esc(p.get('name', idx))}'>"
            else:
                pic = "<div class='sub'>(no image)</div>"
            lines = [
                f"<div class='rank'>#{rank}</div>",
                f"<div class='name'>{esc(p.get('name', run.names[idx]))} (frame {idx})</div>",
            ]
            if p.get("gain") is not None:
                lines.append(f"<div>gain <b class='gain'>{num(p['gain'])}</b> {unit}</div>")
            if p.get("coverage") is not None:
                lines.append(
                    f"<div>coverage after: <span class='cov'>{p['coverage']:.1%}</span></div>"
                )
            if p.get("score") is not None:
                lines.append(f"<div>score {num(p['score'])}</div>")
            if p.get("term"):
                lines.append(f"<div>won by the <b>{esc(str(p['term']))}</b> term</div>")
            newc = list(p.get("new_concepts") or [])
            if newc:
                lines.append(
                    "<div>new concepts: "
                    + "".join(chip(c) for c in newc[:24])
                    + (f" +{len(newc) - 24}" if len(newc) > 24 else "")
                    + "</div>"
                )
            if p.get("filled"):
                lines.append("<div><span class='badge'>fill rule</span></div>")
            cards.append(
                f"<figure class='pick' data-rank='{rank}' data-index='{idx}' "
                f"data-gain='{esc(p.get('gain'))}'>{pic}{''.join(lines)}</figure>"
            )
        more = (
            f"<p class='sub'>The first {max_strip} of {len(picks)} picks are shown; the "
            "rest are in selection.json.</p>"
            if len(picks) > max_strip
            else ""
        )
        gain_txt = (
            f" <b>gain</b> is the marginal utility of the frame when it was picked: "
            f"the {unit} it covers that no earlier pick covered."
            if unit
            else ""
        )
        if run.terms:
            gain_txt += (
                " <b>score</b> is its gain in the selector's whole objective (the weighted sum "
                f"of the {' and '.join(run.terms)} terms), and <b>won by</b> names the term "
                "that gave the most of it."
            )
        self.parts.append(
            "<h2 id='picks'>Selected frames, in pick order</h2>"
            f"<p class='cap'>The {len(picks)} frames written to images/ and image_list.txt, "
            f"in the order the selector chose them.{gain_txt}"
            + (
                " <b>new concepts</b> are concepts no earlier pick showed."
                if run.conmax3d is not None
                else ""
            )
            + f"</p><div class='strip' id='strip'>{''.join(cards)}</div>{more}"
        )

    def cameras(self) -> None:
        fvs = self.run.artifacts.get("fvs") or {}
        centers = fvs.get("centers")
        if centers is None:
            for arrs in self.run.artifacts.values():
                if "centers" in arrs:
                    centers = arrs["centers"]
                    break
        if centers is None or np.asarray(centers).ndim != 2 or len(centers) < 2:
            if self.run.method == "fvs":
                self.parts.append(
                    "<div class='warn'>This FVS run stored no camera centres "
                    "(artifacts/fvs.npz: centers), so no camera plot.</div>"
                )
            return
        fg.camera_topview(self.fig_dir / "cameras.svg", np.asarray(centers), self.run.pick_indices)
        self.parts.append(
            "<h2 id='cameras'>Camera positions</h2><figure class='fig'>"
            f"<img src='{self.rel('cameras.svg')}' alt='camera positions'><figcaption>Every "
            "camera centre seen from above (projected on the two directions in which the "
            "cameras spread most), the selected ones in red, numbered in pick order. A good "
            "selection spreads over the whole capture path.</figcaption></figure>"
        )

    def nav(self) -> str:
        """Links to the sections the page has."""
        found = re.findall(r"<h2 id='([\w-]+)'>(.*?)</h2>", "".join(self.parts))
        links = "".join(f"<a href='#{i}'>{re.sub(r'<[^>]+>', '', t)}</a>" for i, t in found)
        return f"<nav>{links}</nav>" if links else ""

    def html(self) -> str:
        sel = self.run.selection
        inp = sel.get("input") or {}
        title = f"conmax3d report: {Path(str(inp.get('path', self.run.run_dir))).name}"
        return (
            "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='viewport' content='width=device-width'><title>{esc(title)}</title>"
            f"<style>{CSS}</style></head><body><main><h1>{esc(title)}</h1>"
            f"<p class='sub'>{esc(len(self.run.picks))} of {esc(self.run.n_frames)} frames "
            f"selected by <b>{esc(self.run.method)}</b> &middot; written "
            f"{esc(sel.get('created', '?'))} by conmax3d {esc(sel.get('conmax3d_version', '?'))}"
            f"</p>{self.nav()}"
            + "\n".join(self.parts)
            + "<footer>Made from selection.json and artifacts/ of this run folder; nothing was "
            "recomputed. Figures are in report/.</footer></main></body></html>\n"
        )


def _auto_rule(curve: np.ndarray, is_view: bool, n_pool: int, k_auto: dict | None) -> AutoK:
    """What ``-k auto`` chooses on ``curve``: with the run's own settings when it chose k,
    else with the rule's defaults within the pool."""
    if k_auto:
        return auto_k(
            curve,
            name=str(k_auto.get("curve", "view")),
            target=float(k_auto["target"]),
            k_min=int(k_auto["k_min"]),
            k_max=int(k_auto["k_max"]),
        )
    return auto_k(curve, name="view" if is_view else "objective", pool=n_pool)
