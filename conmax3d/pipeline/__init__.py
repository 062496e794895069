"""The end-to-end pipeline: ``select()`` and writing its outputs."""

from conmax3d.pipeline.select import Selection, select

__all__ = ["Selection", "select"]
