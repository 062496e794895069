"""The compiled CPU tile rasterizer: JIT build, caching, and its autograd Function.

The C++ source (``csrc/raster.cpp``) is compiled with ``torch.utils.cpp_extension.load``
on first use (g++ and ninja are needed) into ``<extensions dir>/raster_<digest>``, where
the digest covers the source, the compiler flags and the torch and Python versions, so that
later processes load the built library instead of compiling again (30-60 s the first time
on 2 cores). The extensions dir is ``$CONMAX3D_EXTENSIONS_DIR``, else
``$TORCH_EXTENSIONS_DIR/conmax3d``, else ``$XDG_CACHE_HOME/torch_extensions/conmax3d``
(``~/.cache/torch_extensions/conmax3d``): compiled code lives apart from the conmax3d data
cache (``$CONMAX3D_CACHE``), so that pointing that cache elsewhere (tests do) does not
force a rebuild.

Threading: the extension uses OpenMP and shares torch's ``libgomp``, so
``torch.set_num_threads`` sets its thread count too. Set ``OMP_WAIT_POLICY=PASSIVE`` in the
environment before torch starts, since OpenMP reads it once: spinning OpenMP threads made
torch 10-30x slower when another process was using the other core. This module sets it
(``setdefault``) when it is imported before torch; an entry point that imports torch
earlier (the CLI) should set it itself, first thing.
"""

from __future__ import annotations

import hashlib
import logging
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from conmax3d.errors import ConMax3DError

if TYPE_CHECKING:
    import torch

log = logging.getLogger(__name__)

if "torch" not in sys.modules:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

_SOURCE = Path(__file__).with_name("csrc") / "raster.cpp"
_CFLAGS = ["-O3", "-fopenmp"]
_LDFLAGS = ["-fopenmp"]
_lock = threading.Lock()
_module: Any = None

#: Seconds the last compilation took (None when the library came from the cache).
last_build_seconds: float | None = None


def extensions_root() -> Path:
    """Where compiled extensions are kept (see the module docstring)."""
    env = os.environ.get("CONMAX3D_EXTENSIONS_DIR")
    if env:
        return Path(env)
    env = os.environ.get("TORCH_EXTENSIONS_DIR")
    if env:
        return Path(env) / "conmax3d"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "torch_extensions" / "conmax3d"


def extension_dir() -> Path:
    """The build folder of the current source, flags, torch and Python versions."""
    import torch

    h = hashlib.sha256(_SOURCE.read_bytes())
    h.update(" ".join(_CFLAGS + _LDFLAGS).encode())
    h.update(torch.__version__.encode())
    # Two environments with the same torch version still build against different include
    # paths; sharing one folder made each rebuild the other's (and a killed rebuild left
    # its lock behind).
    h.update(str(Path(torch.__file__).resolve().parent).encode())
    h.update(sys.version.encode())
    return extensions_root() / f"raster_{h.hexdigest()[:16]}"


@contextmanager
def build_lock(build: Path) -> Iterator[None]:
    """Hold the build folder's ``flock`` and clear a lock file a killed build left.

    torch's own build lock is a plain file (``lock``) that a live build deletes when it
    ends; a build killed mid-way (Ctrl-C, a timeout) leaves it, and every later load then
    waits for it forever. Every conmax3d build of ``build`` takes this ``flock`` first,
    which the kernel releases when its holder dies, so whoever holds it knows that a
    ``lock`` file there belongs to no live build.
    """
    import fcntl

    with open(build / ".conmax3d.flock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            stale = build / "lock"
            if stale.exists():
                log.warning("removing the lock file a killed rasterizer build left: %s", stale)
                stale.unlink(missing_ok=True)
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def load_extension() -> Any:
    """Build (first time) or load the rasterizer extension module.

    Raises:
        ConMax3DError: The compiler or ninja is missing, or the build failed.
    """
    global _module, last_build_seconds
    with _lock:
        if _module is not None:
            return _module
        from torch.utils import cpp_extension

        build = extension_dir()
        build.mkdir(parents=True, exist_ok=True)
        name = "conmax3d_raster_" + build.name.split("_", 1)[1]
        cached = any(build.glob(f"{name}*.so"))
        t0 = time.perf_counter()
        try:
            with build_lock(build):
                _module = cpp_extension.load(
                    name=name,
                    sources=[str(_SOURCE)],
                    extra_cflags=list(_CFLAGS),
                    extra_ldflags=list(_LDFLAGS),
                    build_directory=str(build),
                    verbose=False,
                )
        except (RuntimeError, OSError, ImportError) as exc:
            raise ConMax3DError(
                f"could not build the CPU rasterizer (needs g++ and ninja): {exc}"
            ) from exc
        if not cached:
            last_build_seconds = time.perf_counter() - t0
            log.info("built the CPU rasterizer in %.1f s (%s)", last_build_seconds, build)
        return _module


def bin_gaussians(
    means2d: torch.Tensor,
    radii: torch.Tensor,
    conics: torch.Tensor,
    opacities: torch.Tensor,
    depths: torch.Tensor,
    width: int,
    height: int,
    tile: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-tile lists of the Gaussians whose footprint box touches the tile.

    The box is ``mean ± radius``, shrunk to the ellipse where ``o exp(-power)`` can still
    reach 1/255 (faint Gaussians cover fewer tiles); pixels outside it would skip the
    Gaussian anyway, so the image does not depend on the box.

    Args:
        means2d: ``(n, 2)`` pixel positions.
        radii: ``(n, 2)`` integer half-widths of the box in pixels (0: culled).
        conics: ``(n, 3)`` inverse 2D covariances.
        opacities: ``(n,)`` opacities.
        depths: ``(n,)`` sort keys, front (small) to back.
        width: Image width.
        height: Image height.
        tile: Tile side in pixels (1 to 32).

    Returns:
        ``offsets`` ``(n_tiles + 1,)`` and ``ids`` ``(sum of list lengths,)``: the list of
        tile ``t`` (row-major) is ``ids[offsets[t]:offsets[t + 1]]``, sorted by depth.
    """
    import torch

    ext = load_extension()
    dtype = means2d.dtype
    offsets, ids = ext.bin_gaussians(
        means2d.detach().contiguous(),
        radii.to(torch.int32).contiguous(),
        conics.detach().to(dtype).contiguous(),
        opacities.detach().to(dtype).contiguous(),
        depths.detach().to(dtype).contiguous(),
        int(width),
        int(height),
        int(tile),
    )
    return offsets, ids


def _make_function() -> Any:
    import torch

    class _Rasterize(torch.autograd.Function):
        @staticmethod
        def forward(
            ctx: Any,
            means2d: torch.Tensor,
            conics: torch.Tensor,
            opacities: torch.Tensor,
            colors: torch.Tensor,
            background: torch.Tensor,
            offsets: torch.Tensor,
            ids: torch.Tensor,
            width: int,
            height: int,
            tile: int,
        ) -> tuple[torch.Tensor, torch.Tensor]:
            ext = load_extension()
            args = [t.contiguous() for t in (means2d, conics, opacities, colors, background)]
            image, fin_t, last = ext.rasterize_forward(*args, offsets, ids, width, height, tile)
            ctx.save_for_backward(*args, offsets, ids, fin_t, last)
            ctx.dims = (width, height, tile)
            ctx.mark_non_differentiable(last)
            return image, 1.0 - fin_t

        @staticmethod
        def backward(ctx: Any, g_image: torch.Tensor, g_alpha: torch.Tensor) -> Any:
            ext = load_extension()
            means2d, conics, opac, colors, bg, offsets, ids, fin_t, last = ctx.saved_tensors
            width, height, tile = ctx.dims
            if g_image is None:
                g_image = torch.zeros((height, width, 3), dtype=means2d.dtype)
            if g_alpha is None:
                g_alpha = torch.zeros((height, width), dtype=means2d.dtype)
            gm, gc, go, gcol = ext.rasterize_backward(
                means2d,
                conics,
                opac,
                colors,
                bg,
                offsets,
                ids,
                width,
                height,
                tile,
                fin_t,
                last,
                g_image,
                g_alpha,
            )
            g_bg = (g_image * fin_t[..., None]).sum(dim=(0, 1))
            return gm, gc, go, gcol, g_bg, None, None, None, None, None

    return _Rasterize


_function: Any = None


def rasterize(
    means2d: torch.Tensor,
    conics: torch.Tensor,
    opacities: torch.Tensor,
    colors: torch.Tensor,
    depths: torch.Tensor,
    radii: torch.Tensor,
    width: int,
    height: int,
    *,
    tile: int = 8,
    background: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Composite projected Gaussians front to back on the CPU (differentiable).

    Args:
        means2d: ``(n, 2)`` pixel positions (pixel ``(i, j)`` is sampled at ``(j+.5, i+.5)``).
        conics: ``(n, 3)`` inverse 2D covariances ``(a, b, c)`` = ``[[a, b], [b, c]]``.
        opacities: ``(n,)`` in [0, 1].
        colors: ``(n, 3)``.
        depths: ``(n,)`` sort keys (no gradient).
        radii: ``(n, 2)`` integer box half-widths in pixels, 0 for culled Gaussians; the box
            must contain every pixel where the Gaussian reaches alpha 1/255 (3.33 sigma).
        width: Image width.
        height: Image height.
        tile: Tile side in pixels (4 to 8 is fastest on a CPU).
        background: ``(3,)`` colour behind the Gaussians (default black).

    Returns:
        ``image (H, W, 3)`` and ``alpha (H, W)``; gradients flow to means2d, conics,
        opacities, colors and background.
    """
    import torch

    global _function
    if _function is None:
        _function = _make_function()
    dtype = means2d.dtype
    if background is None:
        background = torch.zeros(3, dtype=dtype)
    offsets, ids = bin_gaussians(means2d, radii, conics, opacities, depths, width, height, tile)
    return _function.apply(
        means2d,
        conics.to(dtype),
        opacities.to(dtype),
        colors.to(dtype),
        background.to(dtype),
        offsets,
        ids,
        int(width),
        int(height),
        int(tile),
    )
