"""Shared helpers of the study tests (not a test module): tiny settings and output checks."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# Fewer path samples: the runs stay real PathProblem runs, only cheaper (tests must stay fast).
SMALL = {"n_samples": 30}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def check_png(path: Path) -> None:
    """A real, non-blank PNG: signature, size, decodable, and pixels that vary."""
    from matplotlib.image import imread

    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert len(data) > 5_000, f"{path} is suspiciously small ({len(data)} bytes)"
    image = imread(path)  # (H, W, 3 or 4) floats in [0, 1]
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200, image.shape
    assert float(image[..., :3].std()) > 0.03, f"{path} looks blank"
    rgb = (image[::2, ::2, :3] * 255).astype(np.int64)  # (H/2, W/2, 3)
    colours = np.unique(rgb[..., 0] * 65536 + rgb[..., 1] * 256 + rgb[..., 2])
    assert colours.size > 50, f"{path} has too few colours ({colours.size})"


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def num(text: str) -> float:
    return float(text) if text not in ("", "None") else float("nan")
