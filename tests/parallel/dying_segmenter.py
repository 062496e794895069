"""A real segmenter whose worker process exits abruptly at one frame (fault injection)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from conmax3d.features.segmenters.classical import FelzenszwalbSegmenter


@dataclass
class DyingSegmenter(FelzenszwalbSegmenter):
    """Felzenszwalb, except that the process segmenting the image whose pixel sum is
    ``die_on`` exits with status 17, as a worker killed mid-frame (out of memory, a node
    lost) would: the first ``times`` times only, counted in files under ``marker_dir``."""

    die_on: int = -1
    marker_dir: str = ""
    times: int = 1

    def segment(self, image: np.ndarray) -> np.ndarray:
        if int(image.astype(np.int64).sum()) == self.die_on:
            n = len(os.listdir(self.marker_dir))
            if n < self.times:
                with open(os.path.join(self.marker_dir, f"death{n}"), "w") as f:
                    f.write(str(os.getpid()))
                os._exit(17)
        return super().segment(image)

    def params(self) -> dict[str, object]:
        # The same cache entries as plain Felzenszwalb: the masks are the same.
        return FelzenszwalbSegmenter(self.scale, self.sigma, self.min_size_frac).params()
