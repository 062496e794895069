"""The HTML report of a selection run: why these frames, is k right, how good the concepts are.

:func:`write_report` reads a run folder (``selection.json``, ``artifacts/*.npz``, ``images/``)
and writes ``report.html`` plus its figures in ``report/``; it never recomputes the pipeline.
"""

from conmax3d.explain.report import write_report

__all__ = ["write_report"]
