"""The ``conmax3d bench`` command: configs, scenes, runs, oracles and summaries."""
