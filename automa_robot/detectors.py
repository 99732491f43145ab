"""Open-vocabulary detection as a label source: OWL-ViT from a local weights folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

BATCH = 16


class OwlVitDetector:
    """Locates a named object in each frame: the centre of OWL-ViT's best box for it."""

    def __init__(self, weights: Path, threshold: float = 0.1) -> None:
        import torch
        from transformers import OwlViTForObjectDetection, OwlViTProcessor
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        self.torch = torch
        self.processor = OwlViTProcessor.from_pretrained(weights, local_files_only=True)
        self.model = OwlViTForObjectDetection.from_pretrained(weights, local_files_only=True)
        self.model.eval()
        self.threshold = threshold

    @staticmethod
    def query(name: str) -> str:
        """The text query for a labelled object name (cubes are named by colour)."""
        from automa_robot.palette import PALETTE

        return f"a photo of a {name} block" if name in PALETTE else f"a photo of a {name}"

    def locate(self, demo: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame (u, v) pixels of ``name`` and whether the detection clears the threshold."""
        key = next(k for k in demo["obs"] if k.endswith("_image"))
        frames = demo["obs"][key][:]
        height, width = frames.shape[1:3]
        uv = np.zeros((len(frames), 2), dtype=np.float32)
        found = np.zeros(len(frames), dtype=bool)
        text = self.query(name)
        for start in range(0, len(frames), BATCH):
            batch = list(frames[start : start + BATCH])
            inputs = self.processor(text=[[text]] * len(batch), images=batch, return_tensors="pt")
            with self.torch.no_grad():
                outputs = self.model(**inputs)
            scores = outputs.logits[..., 0].sigmoid()  # (B, boxes)
            best = scores.argmax(dim=1)
            rows = self.torch.arange(len(batch))
            boxes = outputs.pred_boxes[rows, best].numpy()  # (cx, cy, w, h) in [0, 1]
            # Box coordinates span the image edge to edge; pixel centres sit at integers.
            uv[start : start + len(batch), 0] = boxes[:, 0] * width - 0.5
            uv[start : start + len(batch), 1] = boxes[:, 1] * height - 0.5
            found[start : start + len(batch)] = scores[rows, best].numpy() > self.threshold
        return uv, found
