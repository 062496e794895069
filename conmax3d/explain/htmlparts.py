"""Small HTML pieces of the report: the style sheet, escaping, number formats, chips, tables."""

from __future__ import annotations

import html
from collections.abc import Iterable
from typing import Any

from conmax3d.explain import analysis as an

FIG_DIR = "report"

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
 margin:0;background:#f6f7f9;color:#1d2330;line-height:1.45}
main{max-width:1240px;margin:0 auto;padding:18px 28px 60px}
h1{font-size:26px;margin:8px 0 2px}h2{font-size:20px;margin:34px 0 6px;
 border-bottom:2px solid #dde2ea;padding-bottom:4px}h3{font-size:15px;margin:16px 0 4px}
.sub{color:#5a6372;margin:0 0 10px}.cap{color:#414a59;font-size:14px;max-width:1000px}
table.kv{border-collapse:collapse;font-size:14px;background:#fff}
table.kv td,table.kv th{border:1px solid #dde2ea;padding:4px 10px;text-align:left;
 vertical-align:top}table.kv th{background:#eef1f5;font-weight:600;white-space:nowrap}
.cols{display:flex;gap:28px;flex-wrap:wrap;align-items:flex-start}
.wide{max-width:560px}
nav{font-size:14px;margin:6px 0 0}nav a{margin-right:14px;color:#1f4e79}
.verdict{padding:10px 14px;border-radius:6px;margin:10px 0;max-width:1000px;font-size:15px}
.v-small{background:#fde8e8;border-left:5px solid #c00000}
.v-good{background:#e6f4ea;border-left:5px solid #2e7d32}
.v-wasteful{background:#fff4e0;border-left:5px solid #e69a00}
.strip{display:flex;flex-wrap:wrap;gap:10px}
.pick{background:#fff;border:1px solid #dde2ea;border-radius:6px;padding:6px;width:200px;
 margin:0;font-size:12.5px}.pick img{width:200px;height:150px;object-fit:contain;display:block;
 border-radius:3px;background:#eef1f5}
.pick .rank{font-weight:700;font-size:14px}.pick .name{color:#5a6372;word-break:break-all}
.chip{display:inline-block;border-radius:9px;padding:0 7px;margin:1px 2px;color:#fff;
 font-size:11.5px;font-weight:600;text-shadow:0 0 2px rgba(0,0,0,.6)}
.badge{background:#e69a00;color:#fff;border-radius:4px;padding:0 5px;font-size:11px}
figure.fig{background:#fff;border:1px solid #dde2ea;border-radius:6px;margin:12px 0;
 padding:10px}figure.fig img{max-width:100%;display:block}
figcaption{font-size:13.5px;color:#414a59;margin-top:6px}
table.gallery{border-collapse:collapse;background:#fff}
table.gallery td{border-bottom:1px solid #e6e9ef;padding:5px 8px;vertical-align:middle}
table.gallery td.lab{min-width:150px;font-size:13px;white-space:nowrap}
.sw{display:inline-block;width:13px;height:13px;border-radius:3px;vertical-align:-2px;
 margin-right:5px;border:1px solid rgba(0,0,0,.25)}
.warn{background:#fff4e0;border-left:5px solid #e69a00;padding:6px 12px;margin:6px 0}
footer{color:#7a8290;font-size:12.5px;margin-top:40px}
"""


def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def num(x: Any) -> str:
    """A number as the page shows it (integers with thousands separators)."""
    if x is None:
        return "-"
    if isinstance(x, bool) or not isinstance(x, int | float):
        return esc(x)
    if float(x).is_integer():
        return f"{int(x):,}"
    return f"{x:,.4g}" if abs(x) < 1000 else f"{x:,.1f}"


def chip(c: int, text: str | None = None) -> str:
    rgb = an.concept_rgb(int(c))
    label = text if text is not None else ("outlier" if c < 0 else f"c{c}")
    light = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2] > 0.62
    ink = "color:#1d2330;text-shadow:none;" if light else ""
    return (
        f'<span class="chip" style="background:{an.rgb_hex(rgb)};{ink}" '
        f'data-concept="{int(c)}">{esc(label)}</span>'
    )


def short(x: Any, limit: int = 160) -> str:
    """A stats value for the page: numbers formatted, long lists and strings shortened."""
    if isinstance(x, list | tuple):
        text = ", ".join(str(v) for v in x[:12]) + (
            f" ... ({len(x)} in all)" if len(x) > 12 else ""
        )
        return esc(text or "none")
    if isinstance(x, str) and len(x) > limit:
        return esc(x[: limit - 3] + "...")
    return num(x)


def kv(rows: Iterable[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{esc(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="kv">{body}</table>'
