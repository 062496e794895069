"""The reconstruction-backend role: train on posed frames, render other poses.

A backend is a dataclass of training settings with a ``name`` and
``fit_render(scene, ctx) -> Reconstruction``. Every backend (``splat-cpu``, ``gsplat``)
takes the same :class:`ReconScene` and returns renders at the scene's test cameras, so
that the harness never branches on which backend runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from conmax3d.progress import ProgressCallback, no_progress
from conmax3d.registry import Registry

#: Reconstruction backends by name; importing :mod:`.backends` registers the built-in ones.
BACKENDS: Registry[Any] = Registry("reconstruction backend", "conmax3d.bench.splat.backends")


@dataclass
class ReconScene:
    """Posed training frames and the cameras to render, at the training resolution.

    Attributes:
        train_images: ``uint8 (n, H, W, 3)`` training frames.
        train_c2w: ``(n, 4, 4)`` camera-to-world, OpenCV axes (x right, y down, z forward).
        train_K: ``(n, 3, 3)`` intrinsics scaled to ``(W, H)``.
        test_c2w: ``(m, 4, 4)`` cameras to render.
        test_K: ``(m, 3, 3)``.
        points: ``(P, 3)`` initial points (COLMAP sparse points), or None to initialise
            randomly inside the cameras' frustums between ``near_far``.
        colors: ``(P, 3)`` point colours in [0, 1], or None.
        near_far: ``(2,)`` scene bounds used for random initialisation.
    """

    train_images: np.ndarray
    train_c2w: np.ndarray
    train_K: np.ndarray
    test_c2w: np.ndarray
    test_K: np.ndarray
    points: np.ndarray | None = None
    colors: np.ndarray | None = None
    near_far: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        """Training resolution ``(W, H)``."""
        return int(self.train_images.shape[2]), int(self.train_images.shape[1])


@dataclass
class TrainContext:
    """Inputs shared by every backend besides the scene.

    Attributes:
        seed: Seed of the trainer's randomness (initialisation, anything stochastic).
        progress: Progress callback (stage "train").
        threads: CPU threads the backend may use (None: leave torch's default).
    """

    seed: int = 0
    progress: ProgressCallback = no_progress
    threads: int | None = None


@dataclass
class Reconstruction:
    """What a backend returns.

    Attributes:
        renders: ``float32 (m, H, W, 3)`` in [0, 1], one per test camera.
        stats: Training summary (``n_gaussians``, ``iterations``, ``final_loss``...).
        timings: Seconds (``train``, ``render``).
    """

    renders: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Backend(Protocol):
    """Trains a reconstruction on posed frames and renders test poses."""

    name: str

    def fit_render(self, scene: ReconScene, ctx: TrainContext) -> Reconstruction: ...

    def params(self) -> dict[str, Any]: ...

    # Optional: ``check() -> list[str]``, the problems (missing compiler, GPU, package) that
    # would stop a training; run_bench calls it before the first run when it exists.
