"""Small line, marker and histogram plots written as SVG text, for the report.

The report's three plots (coverage curve, embedding distances, camera top view) are
simple enough not to need a plotting library: importing Matplotlib and laying out its
figures took most of a warm ``conmax3d select`` with the report. An :class:`SvgPlot` is one
set of axes with linear scales; marks are added in data coordinates and
:meth:`SvgPlot.save` writes the file with its ticks, grid and legend.
Browsers show an SVG in an ``<img>`` as they show a PNG, and it stays sharp when zoomed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import NamedTuple

import numpy as np

FONT = "font-family='DejaVu Sans, Arial, sans-serif'"


def nice_ticks(lo: float, hi: float, count: int = 6, *, integer: bool = False) -> list[float]:
    """About ``count`` round tick values covering ``[lo, hi]`` (steps 1, 2, 2.5 or 5 x 10^e)."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(count - 1, 1)
    exp = math.floor(math.log10(raw))
    step = next(m * 10.0**exp for m in (1, 2, 2.5, 5, 10) if m * 10.0**exp >= raw * 0.999)
    if integer:
        step = max(1.0, round(step))
    first = math.ceil(lo / step - 1e-9) * step
    ticks = []
    t = first
    while t <= hi + step * 1e-9:
        ticks.append(round(t, 10))
        t += step
    return ticks


class _Key(NamedTuple):
    """One legend entry: what its swatch is (``line``, ``square`` or ``dot``) and says."""

    kind: str
    color: str
    label: str
    width: float = 2.0
    dash: str | None = None


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v - round(v)) < 1e-9 else f"{v:g}"


@dataclass
class SvgPlot:
    """One set of axes; see the module docstring.

    Attributes:
        xlim: Data range of the x axis.
        ylim: Data range of the y axis.
        width: Image width (px).
        height: Image height (px).
        title: Title above the axes.
        xlabel: Label under the x axis.
        ylabel: Label left of the y axis.
        integer_x: Integer ticks on the x axis.
        percent_y: Show y ticks as percentages (values are fractions).
        legend_at: ``"lower right"``, ``"upper right"`` or ``"upper left"``.
    """

    xlim: tuple[float, float]
    ylim: tuple[float, float]
    width: int = 900
    height: int = 420
    title: str = ""
    xlabel: str = ""
    ylabel: str = ""
    integer_x: bool = False
    percent_y: bool = False
    legend_at: str = "lower right"
    _marks: list[str] = field(default_factory=list, init=False)
    _legend: list[_Key] = field(default_factory=list, init=False)

    # Plot area inside the image: room for the title, labels and tick values.
    LEFT, RIGHT, TOP, BOTTOM = 70, 20, 36, 52

    def __post_init__(self) -> None:
        x0, x1 = self.xlim
        y0, y1 = self.ylim
        self.xlim = (x0, x1 if x1 > x0 else x0 + 1.0)
        self.ylim = (y0, y1 if y1 > y0 else y0 + 1.0)

    def sx(self, x: float) -> float:
        """Image x of data x."""
        x0, x1 = self.xlim
        return self.LEFT + (x - x0) / (x1 - x0) * (self.width - self.LEFT - self.RIGHT)

    def sy(self, y: float) -> float:
        """Image y of data y (up is up)."""
        y0, y1 = self.ylim
        return (
            self.height
            - self.BOTTOM
            - (y - y0) / (y1 - y0) * (self.height - self.TOP - self.BOTTOM)
        )

    def line(
        self,
        xs: Sequence[float] | np.ndarray,
        ys: Sequence[float] | np.ndarray,
        *,
        color: str,
        width: float = 2.0,
        dash: str | None = None,
        label: str | None = None,
    ) -> None:
        """A polyline through the points."""
        pts = " ".join(
            f"{self.sx(float(x)):.1f},{self.sy(float(y)):.1f}" for x, y in zip(xs, ys, strict=True)
        )
        style = f" stroke-dasharray='{dash}'" if dash else ""
        self._marks.append(
            f"<polyline points='{pts}' fill='none' stroke='{color}' stroke-width='{width}'"
            f"{style} stroke-linejoin='round'/>"
        )
        if label:
            self._legend.append(_Key("line", color, label, width, dash))

    def markers(
        self,
        xs: Sequence[float] | np.ndarray,
        ys: Sequence[float] | np.ndarray,
        *,
        color: str,
        size: float = 4.0,
        square: bool = False,
        edge: str | None = None,
        label: str | None = None,
    ) -> None:
        """A circle (or square) of radius ``size`` px at each point."""
        stroke = f" stroke='{edge}' stroke-width='1'" if edge else ""
        for x, y in zip(xs, ys, strict=True):
            cx, cy = self.sx(float(x)), self.sy(float(y))
            if square:
                self._marks.append(
                    f"<rect x='{cx - size:.1f}' y='{cy - size:.1f}' width='{2 * size:.1f}' "
                    f"height='{2 * size:.1f}' fill='{color}'{stroke}/>"
                )
            else:
                self._marks.append(
                    f"<circle cx='{cx:.1f}' cy='{cy:.1f}' r='{size:.1f}' fill='{color}'{stroke}/>"
                )
        if label:
            self._legend.append(_Key("square" if square else "dot", color, label))

    def hline(self, y: float, *, color: str, width: float = 0.8, dash: str | None = None) -> None:
        """A horizontal line across the axes."""
        self.line(self.xlim, (y, y), color=color, width=width, dash=dash)

    def vline(self, x: float, *, color: str, width: float = 1.5, dash: str | None = None) -> None:
        """A vertical line across the axes."""
        self.line((x, x), self.ylim, color=color, width=width, dash=dash)

    def text(
        self,
        x: float,
        y: float,
        s: str,
        *,
        dx: float = 0.0,
        dy: float = 0.0,
        size: int = 12,
        color: str = "#333333",
    ) -> None:
        """Text at a data point, offset by ``(dx, dy)`` px (``dy`` > 0: down)."""
        self._marks.append(
            f"<text x='{self.sx(x) + dx:.1f}' y='{self.sy(y) + dy:.1f}' font-size='{size}' "
            f"fill='{color}' {FONT}>{escape(s)}</text>"
        )

    def histogram(
        self,
        edges: np.ndarray,
        heights: np.ndarray,
        *,
        color: str,
        filled: bool,
        label: str | None = None,
    ) -> None:
        """Bars (``filled``) or their outline as a step line, over bins ``edges``."""
        e, h = np.asarray(edges, dtype=float), np.asarray(heights, dtype=float)
        if filled:
            base = self.sy(self.ylim[0])
            for a, b, v in zip(e[:-1], e[1:], h, strict=True):
                if v > 0:
                    top = self.sy(float(v))
                    self._marks.append(
                        f"<rect x='{self.sx(a):.1f}' y='{top:.1f}' "
                        f"width='{max(self.sx(b) - self.sx(a), 0.5):.1f}' "
                        f"height='{base - top:.1f}' fill='{color}'/>"
                    )
            if label:
                self._legend.append(_Key("square", color, label))
        else:
            xs = np.repeat(e, 2)
            ys = np.concatenate([[0.0], np.repeat(h, 2), [0.0]])
            self.line(xs, ys, color=color, width=2.0, label=label)

    def _axes(self) -> list[str]:
        out = []
        x0, y0 = self.sx(self.xlim[0]), self.sy(self.ylim[0])
        x1, y1 = self.sx(self.xlim[1]), self.sy(self.ylim[1])
        for t in nice_ticks(*self.xlim, 8, integer=self.integer_x):
            x = self.sx(t)
            out.append(
                f"<line x1='{x:.1f}' y1='{y1:.1f}' x2='{x:.1f}' y2='{y0:.1f}' "
                "stroke='#000' stroke-opacity='0.12'/>"
            )
            out.append(
                f"<text x='{x:.1f}' y='{y0 + 16:.1f}' font-size='11' "
                f"text-anchor='middle' {FONT}>{_fmt(t)}</text>"
            )
        for t in nice_ticks(*self.ylim, 6):
            y = self.sy(t)
            value = f"{t:.0%}" if self.percent_y else _fmt(t)
            out.append(
                f"<line x1='{x0:.1f}' y1='{y:.1f}' x2='{x1:.1f}' y2='{y:.1f}' "
                "stroke='#000' stroke-opacity='0.12'/>"
            )
            out.append(
                f"<text x='{x0 - 6:.1f}' y='{y + 4:.1f}' font-size='11' "
                f"text-anchor='end' {FONT}>{value}</text>"
            )
        out.append(
            f"<rect x='{x0:.1f}' y='{y1:.1f}' width='{x1 - x0:.1f}' "
            f"height='{y0 - y1:.1f}' fill='none' stroke='#444'/>"
        )
        mid_x, mid_y = (x0 + x1) / 2, (y0 + y1) / 2
        if self.title:
            out.append(
                f"<text x='{mid_x:.1f}' y='22' font-size='14' text-anchor='middle' "
                f"{FONT}>{escape(self.title)}</text>"
            )
        if self.xlabel:
            out.append(
                f"<text x='{mid_x:.1f}' y='{self.height - 12}' font-size='12' "
                f"text-anchor='middle' {FONT}>{escape(self.xlabel)}</text>"
            )
        if self.ylabel:
            out.append(
                f"<text x='16' y='{mid_y:.1f}' font-size='12' text-anchor='middle' "
                f"transform='rotate(-90 16 {mid_y:.1f})' {FONT}>"
                f"{escape(self.ylabel)}</text>"
            )
        return out

    def _legend_box(self) -> list[str]:
        if not self._legend:
            return []
        row, w = 18, 36 + 7 * max(len(key.label) for key in self._legend)
        h = row * len(self._legend) + 8
        right, bottom = self.sx(self.xlim[1]) - 8, self.sy(self.ylim[0]) - 8
        top = bottom - h if self.legend_at.startswith("lower") else self.sy(self.ylim[1]) + 8
        left = self.sx(self.xlim[0]) + 8 if self.legend_at.endswith("left") else right - w
        out = [
            f"<rect x='{left:.1f}' y='{top:.1f}' width='{w}' height='{h}' fill='#fff' "
            "fill-opacity='0.85' stroke='#ccc'/>"
        ]
        for n, key in enumerate(self._legend):
            y = top + 4 + row * n + row / 2
            if key.kind == "line":
                dash = f" stroke-dasharray='{key.dash}'" if key.dash else ""
                out.append(
                    f"<line x1='{left + 6:.1f}' y1='{y:.1f}' x2='{left + 28:.1f}' "
                    f"y2='{y:.1f}' stroke='{key.color}' stroke-width='{key.width}'{dash}/>"
                )
            elif key.kind == "square":
                out.append(
                    f"<rect x='{left + 12:.1f}' y='{y - 5:.1f}' width='10' height='10' "
                    f"fill='{key.color}'/>"
                )
            else:
                out.append(f"<circle cx='{left + 17:.1f}' cy='{y:.1f}' r='5' fill='{key.color}'/>")
            out.append(
                f"<text x='{left + 34:.1f}' y='{y + 4:.1f}' font-size='11' {FONT}>"
                f"{escape(key.label)}</text>"
            )
        return out

    def svg(self) -> str:
        """The whole image as SVG text."""
        x0, y1 = self.sx(self.xlim[0]), self.sy(self.ylim[1])
        w = self.sx(self.xlim[1]) - x0
        h = self.sy(self.ylim[0]) - y1
        clip = (
            f"<clipPath id='area'><rect x='{x0:.1f}' y='{y1 - 6:.1f}' width='{w:.1f}' "
            f"height='{h + 12:.1f}'/></clipPath>"
        )
        return (
            f"<svg xmlns='http://www.w3.org/2000/svg' width='{self.width}' "
            f"height='{self.height}' viewBox='0 0 {self.width} {self.height}'>"
            f"<defs>{clip}</defs><rect width='100%' height='100%' fill='#fff'/>"
            + "".join(self._axes())
            + "<g clip-path='url(#area)'>"
            + "".join(self._marks)
            + "</g>"
            + "".join(self._legend_box())
            + "</svg>\n"
        )

    def save(self, out: Path) -> None:
        """Write the SVG file."""
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(self.svg(), encoding="utf-8")
