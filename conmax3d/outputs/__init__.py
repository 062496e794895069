"""Outputs: the selection.json document and the folder a selection is written to."""
