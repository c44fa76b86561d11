"""The still-image formats the project reads as frames (observation folders, ``run --frames``,
``imagine --frames``) and sends to services (a VLM's image part, a video model's first frame):
one table, suffix → MIME type, so every entry point accepts the same files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tadreamer.errors import InputFileError

__all__ = ["IMAGE_MIME", "IMAGE_SUFFIXES", "image_files", "is_image", "read_rgb"]

#: Suffix (lower case) → MIME type. PIL reads them all; OpenAI-compatible VLMs and DashScope take them.
IMAGE_MIME: dict[str, str] = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".webp": "image/webp",
}
IMAGE_SUFFIXES: tuple[str, ...] = tuple(IMAGE_MIME)


def is_image(path: Path) -> bool:
    """True for a file name with one of :data:`IMAGE_SUFFIXES` (any case)."""
    return path.suffix.lower() in IMAGE_MIME


def image_files(folder: Path) -> list[Path]:
    """The image files directly in ``folder``, sorted by name."""
    return sorted(p for p in folder.iterdir() if p.is_file() and is_image(p))


def read_rgb(path: Path) -> NDArray[np.uint8]:
    """The image at ``path`` as (H, W, 3) uint8 RGB; an unreadable one names the file."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"))
    except (UnidentifiedImageError, OSError) as exc:
        raise InputFileError(path, f"not a readable image ({exc})") from None
