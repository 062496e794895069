"""EfficientNet-Lite0 on ONNX Runtime, with numpy pre-processing: the efficientnet
embedder's CPU path.

The network and its weights are the wheel's (:func:`load_efficientnet_lite0`). On first use
they are exported once with torch's ONNX exporter into the user cache
(``<cache>/models/``, the file named by the weights' hash and the export settings); from
then on a CPU run imports neither torch nor the exporter. The resize (bilinear, with
antialiasing when shrinking) and the mask pooling (adaptive average pooling) are the
torch path's, written in numpy; the features agree with torch's to float rounding
(tests/features/embedders/test_onnx_lite0.py). Why this path exists, and what it measured:
docs/design.md, "Speed without changing the picks".
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from conmax3d.errors import ConMax3DError
from conmax3d.features.embedders.lite0_weights import load_efficientnet_lite0, weights_file

log = logging.getLogger(__name__)

#: Part of the model file's name: another export recipe makes another file.
EXPORT_VERSION = 1
OPSET = 17


def resize_taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear resampling along one axis as taps: ``(first, weights)``.

    Output ``i`` is ``sum_t weights[i, t] * x[first[i] + t]`` (``weights`` is
    ``float32 (n_out, taps)``, zero past each row's support, rows summing to 1; ``first``
    is ``int64 (n_out,)``). Half-pixel centres; shrinking widens the triangle filter by
    the scale, as torch's ``antialias=True`` and PIL do; enlarging is plain bilinear with
    the source clamped at the edges (torch's ``align_corners=False``).
    """
    scale = n_in / n_out
    support = max(scale, 1.0)
    centre = (np.arange(n_out) + 0.5) * scale
    lo = np.clip(np.floor(centre - support + 0.5).astype(np.int64), 0, n_in)
    hi = np.clip(np.floor(centre + support + 0.5).astype(np.int64), 0, n_in)
    taps = int((hi - lo).max())
    # Rows whose support reaches the far edge start earlier, so that every gathered index
    # lies inside; the taps outside a row's support weigh 0.
    first = np.clip(np.minimum(lo, n_in - taps), 0, None)
    j = first[:, None] + np.arange(taps)[None, :]
    w = np.maximum(0.0, 1.0 - np.abs((j + 0.5 - centre[:, None]) / support))
    w[(j < lo[:, None]) | (j >= hi[:, None])] = 0.0
    w /= w.sum(1, keepdims=True)
    return first, w.astype(np.float32)


def resize_chw(x: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """``float32 (C, H, W)`` resampled to ``(C, *hw)`` by :func:`resize_taps` per axis."""
    x = x.astype(np.float32, copy=False)
    for axis, n_out in ((1, hw[0]), (2, hw[1])):
        if x.shape[axis] != n_out:
            x = _resample_axis(x, axis, n_out)
    return x


def _resample_axis(x: np.ndarray, axis: int, n_out: int) -> np.ndarray:
    first, wt = resize_taps(x.shape[axis], n_out)
    shape = [1] * x.ndim
    shape[axis] = n_out
    out = np.zeros((*x.shape[:axis], n_out, *x.shape[axis + 1 :]), np.float32)
    for t in range(wt.shape[1]):
        out += wt[:, t].reshape(shape) * np.take(x, first + t, axis=axis)
    return out


def pool_weights_np(masks: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """``float32 (n, gh * gw)``: each mask's share of every feature cell, rows summing to 1.

    The cells are adaptive average pooling's bins (row ``i`` spans
    ``floor(i * H / gh)`` to ``ceil((i + 1) * H / gh)``, bins may overlap), summed exactly.
    """
    n, h, w = masks.shape
    gh, gw = grid
    y0 = (np.arange(gh) * h) // gh
    y1 = -((-(np.arange(gh) + 1) * h) // gh)
    x0 = (np.arange(gw) * w) // gw
    x1 = -((-(np.arange(gw) + 1) * w) // gw)
    # Sums over the pieces between consecutive bin edges (one pass over the masks), then
    # running sums over the pieces: a bin is a run of them.
    ey, ex = np.unique(np.r_[y0, y1]), np.unique(np.r_[x0, x1])
    # Along the rows' own (contiguous) axis first: 5x faster than down the columns.
    pieces = np.add.reduceat(masks, ex[:-1], axis=2, dtype=np.int32)
    pieces = np.add.reduceat(pieces, ey[:-1], axis=1).astype(np.int64)
    run = np.zeros((n, ey.size, ex.size), np.int64)
    run[:, 1:, 1:] = pieces.cumsum(1).cumsum(2)
    iy0, iy1 = np.searchsorted(ey, y0), np.searchsorted(ey, y1)
    ix0, ix1 = np.searchsorted(ex, x0), np.searchsorted(ex, x1)
    sums = (
        run[:, iy1][:, :, ix1]
        - run[:, iy0][:, :, ix1]
        - run[:, iy1][:, :, ix0]
        + run[:, iy0][:, :, ix0]
    ).astype(np.float64)
    means = sums / ((y1 - y0)[:, None] * (x1 - x0)[None, :])
    flat = means.reshape(n, -1)
    return (flat / np.maximum(flat.sum(1, keepdims=True), 1e-12)).astype(np.float32)


def model_dir() -> Path:
    """Where exported models are kept: ``models/`` in the default cache folder."""
    from conmax3d.cache import default_cache_dir

    return default_cache_dir() / "models"


@functools.lru_cache(maxsize=4)
def _digest(path: Path) -> str:
    # Once per process: every selector run that embeds makes a new embedder.
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def export_onnx(path: Path) -> None:
    """Export the wheel's EfficientNet-Lite0 feature extractor to ``path`` (atomically)."""
    import torch

    from conmax3d.cache import write_atomic

    class Features(torch.nn.Module):
        def __init__(self, net: Any) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: Any) -> Any:
            return self.net.extract_features(x)

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's notes on constant folding
        out = Path(tmp) / "model.onnx"
        torch.onnx.export(
            Features(load_efficientnet_lite0("cpu")),
            (torch.zeros(1, 3, 224, 224),),
            str(out),
            dynamo=False,
            input_names=["x"],
            output_names=["features"],
            dynamic_axes={"x": {0: "n", 2: "h", 3: "w"}, "features": {0: "n", 2: "gh", 3: "gw"}},
            opset_version=OPSET,
        )
        write_atomic(path, out.read_bytes())
    log.info("exported EfficientNet-Lite0 to %s", path)


def onnx_model_path() -> Path:
    """The exported model for the installed weights, exported first if missing.

    Raises:
        ConMax3DError: It is missing and cannot be exported (no ``onnx`` package, or the
            folder is not writable), with the reason.
    """
    weights = weights_file()
    path = model_dir() / f"efficientnet-lite0-{_digest(weights)}-v{EXPORT_VERSION}.onnx"
    if not path.is_file():
        try:
            export_onnx(path)
        except Exception as exc:
            raise ConMax3DError(f"cannot export EfficientNet-Lite0 to ONNX ({exc})") from exc
    return path


def onnxruntime_available() -> bool:
    """Whether ``onnxruntime`` can be imported here."""
    import importlib.util

    return importlib.util.find_spec("onnxruntime") is not None


_INHERITED: list[Any] = []


class OnnxLite0:
    """An ONNX Runtime session of the feature extractor, made again in a forked process
    (a session's threads do not survive a fork).

    Its thread count follows ``OMP_NUM_THREADS`` (the worker pool sets it to 1 per worker),
    else ONNX Runtime's default.
    """

    def __init__(self) -> None:
        """Find (or export) the model and load it once, so that a damaged file fails here.

        Raises:
            ConMax3DError: The model cannot be exported or loaded.
        """
        self.path = onnx_model_path()
        self._session: Any = None
        self._pid = -1
        try:
            self.session()
        except Exception as exc:
            raise ConMax3DError(
                f"cannot load {self.path} ({str(exc).splitlines()[0][:200]}); "
                "delete it to export it again"
            ) from exc

    def __getstate__(self) -> dict[str, Any]:
        # Sent to a spawned or Ray worker: the path travels, the session is made there.
        return {"path": self.path, "_session": None, "_pid": -1}

    def session(self) -> Any:
        if self._session is None or self._pid != os.getpid():
            import onnxruntime as ort

            if self._session is not None:
                # Made before a fork: freeing it would join threads this process lacks.
                _INHERITED.append(self._session)

            opts = ort.SessionOptions()
            threads = os.environ.get("OMP_NUM_THREADS", "")
            if threads.isdigit():
                opts.intra_op_num_threads = int(threads)
                opts.inter_op_num_threads = 1
            opts.log_severity_level = 3
            # Idle pool threads would otherwise spin after each frame, taking CPU from the
            # segmenter in the same process.
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
            self._session = ort.InferenceSession(
                str(self.path), opts, providers=["CPUExecutionProvider"]
            )
            self._pid = os.getpid()
        return self._session

    def features(self, x: np.ndarray) -> np.ndarray:
        """``float32 (N, 1280, H/32, W/32)`` last feature maps of ``float32 (N, 3, H, W)``."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        return np.asarray(self.session().run(None, {"x": x})[0])
