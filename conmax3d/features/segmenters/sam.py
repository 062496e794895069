"""Segment Anything (SAM) automatic masks, the ConMax3D paper's segmenter.

Optional: it needs the ``segment-anything`` package (``pip install conmax3d[sam]``, which
also needs a ``torchvision`` built for the installed torch) and a checkpoint file given by
path; nothing is downloaded. The model is built from ``segment_anything``'s registry with
random weights and the checkpoint's state dict is loaded into it on the CPU, so a
checkpoint saved from a GPU loads anywhere. The model is built on first use and kept by
the instance.

SAM masks may overlap; they are returned largest first.
"""

from __future__ import annotations

import logging
import os
import pickle
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from conmax3d.errors import (
    ConMax3DError,
    InputError,
    UsageError,
    check_choice,
    check_float,
    check_int,
)
from conmax3d.features.common import (
    check_device,
    check_image,
    component_params,
    resolve_device,
    sort_by_area,
)
from conmax3d.features.segmenters.base import drop_small_masks
from conmax3d.registry import SEGMENTERS

log = logging.getLogger(__name__)

SAM_MODELS = ("vit_b", "vit_l", "vit_h")


def import_segment_anything() -> Any:
    """The ``segment_anything`` module, or a :class:`ConMax3DError` saying how to install it."""
    try:
        import segment_anything
    except ModuleNotFoundError as exc:
        if exc.name == "segment_anything":
            raise ConMax3DError(
                "the sam segmenter needs the segment-anything package: pip install conmax3d[sam]"
            ) from None
        raise ConMax3DError(
            f"segment-anything is installed but cannot be imported ({exc}); it needs torchvision "
            "built for the installed torch: pip install conmax3d[sam]"
        ) from None
    return segment_anything


def records_to_masks(records: list[dict[str, Any]], shape: tuple[int, int]) -> np.ndarray:
    """Masks ``bool (n, H, W)`` from SAM's automatic-mask records, largest first.

    Args:
        records: ``SamAutomaticMaskGenerator.generate`` output with
            ``output_mode="binary_mask"`` (each has a ``"segmentation"`` ``(H, W)`` array).
        shape: ``(H, W)`` of the image, used when there are no records.
    """
    if not records:
        return np.zeros((0, *shape), dtype=bool)
    masks = np.stack([np.asarray(r["segmentation"], dtype=bool) for r in records])
    if masks.shape[1:] != tuple(shape):
        raise ValueError(f"SAM masks have shape {masks.shape[1:]}, expected {tuple(shape)}")
    return sort_by_area(masks)


@SEGMENTERS.register("sam")
@dataclass
class SamSegmenter:
    """SAM's automatic mask generator on a grid of point prompts.

    Args:
        checkpoint: Path of a SAM checkpoint (``sam_vit_b_01ec64.pth`` ...); required when
            segmenting.
        model: Architecture of the checkpoint: ``vit_b``, ``vit_l`` or ``vit_h``.
        points_per_side: The prompt grid is ``points_per_side`` squared points.
        pred_iou_thresh: Keep masks whose predicted IoU is at least this.
        stability_score_thresh: Keep masks whose stability score is at least this.
        box_nms_thresh: IoU above which duplicate masks are suppressed.
        points_per_batch: Prompts decoded together (memory only, not the output).
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
    """

    checkpoint: str | None = None
    model: str = "vit_b"
    points_per_side: int = 32
    pred_iou_thresh: float = 0.8
    stability_score_thresh: float = 0.9
    box_nms_thresh: float = 0.7
    points_per_batch: int = field(default=64, metadata={"runtime": True})
    device: str = field(default="auto", metadata={"runtime": True})

    name: ClassVar[str] = "sam"
    _generator: Any = field(default=None, init=False, repr=False, compare=False)
    _generator_key: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.checkpoint is not None:
            self.checkpoint = os.fspath(self.checkpoint)
        self.model = check_choice("model", self.model, SAM_MODELS)
        self.points_per_side = check_int("points_per_side", self.points_per_side, low=1)
        self.pred_iou_thresh = check_float("pred_iou_thresh", self.pred_iou_thresh, low=0.0)
        self.stability_score_thresh = check_float(
            "stability_score_thresh", self.stability_score_thresh, low=0.0, high=1.0
        )
        self.box_nms_thresh = check_float("box_nms_thresh", self.box_nms_thresh, low=0.0, high=1.0)
        self.points_per_batch = check_int("points_per_batch", self.points_per_batch, low=1)
        self.device = check_device(self.device)

    def _load(self) -> Any:
        key = (
            self.checkpoint,
            self.model,
            self.device,
            self.points_per_side,
            self.pred_iou_thresh,
            self.stability_score_thresh,
            self.box_nms_thresh,
            self.points_per_batch,
        )
        if self._generator is not None and self._generator_key == key:
            return self._generator
        if self.checkpoint is None:
            raise UsageError("sam segmenter needs --sam-checkpoint PATH")
        if not os.path.isfile(self.checkpoint):
            raise InputError(f"SAM checkpoint not found: {self.checkpoint}")
        sa = import_segment_anything()
        import torch

        sam = sa.sam_model_registry[self.model](checkpoint=None)
        try:
            state = torch.load(self.checkpoint, map_location="cpu", weights_only=True)
            sam.load_state_dict(state)
        except (
            RuntimeError,
            OSError,
            KeyError,
            ValueError,
            EOFError,
            pickle.UnpicklingError,
        ) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(
                f"cannot load SAM checkpoint {self.checkpoint} as model {self.model}: {first}"
            ) from None
        device = resolve_device(self.device)
        sam.to(device).eval()
        log.info("loaded SAM %s from %s on %s", self.model, self.checkpoint, device)
        self._generator = sa.SamAutomaticMaskGenerator(
            sam,
            points_per_side=self.points_per_side,
            points_per_batch=self.points_per_batch,
            pred_iou_thresh=self.pred_iou_thresh,
            stability_score_thresh=self.stability_score_thresh,
            box_nms_thresh=self.box_nms_thresh,
            output_mode="binary_mask",
        )
        self._generator_key = key
        return self._generator

    def segment(self, image: np.ndarray) -> np.ndarray:
        """Masks ``bool (n, H, W)`` of ``image`` (``uint8 (H, W, 3)``), largest first."""
        image = check_image(image)
        generator = self._load()
        import torch

        with torch.inference_mode():
            records = generator.generate(image)
        return drop_small_masks(records_to_masks(records, image.shape[:2]))

    def params(self) -> dict[str, Any]:
        """Parameters that change the output, with the segmenter's name."""
        return component_params(self)
