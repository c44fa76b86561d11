"""DashScope Wan's documented limits on the first-frame image, checked before any upload or submit.

From the model references (cited in docs/backends.md): the legacy image-to-video models
(wan2.2-2.6, ``input.img_url``) take width and height in [360, 2000] px and at most 10 MB; wan2.7
(``input.media``) takes [240, 8000] px, an aspect ratio within 1:8-8:1 and at most 20 MB; neither
takes a PNG with a transparency channel. An image outside them is refused by the service after
the request is made; here it is one line naming the image and the limit, and nothing is paid.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from tadreamer.errors import InputFileError

__all__ = ["IMAGE_LIMITS", "ImageLimits", "check_first_frame"]


@dataclass(frozen=True)
class ImageLimits:
    """Accepted first frames: each side within [min_px, max_px], long/short side at most
    ``max_aspect``, file size at most ``max_mb`` MB (read as 10⁶ bytes: the stricter reading)."""

    min_px: int
    max_px: int
    max_mb: int
    max_aspect: float | None = None

    @property
    def max_bytes(self) -> int:
        return self.max_mb * 1_000_000


IMAGE_LIMITS: dict[str, ImageLimits] = {
    "legacy": ImageLimits(360, 2000, 10),
    "media": ImageLimits(240, 8000, 20, max_aspect=8.0),
}


def check_first_frame(path: str | Path, protocol: Literal["media", "legacy"], model: str) -> None:
    """Raise :class:`InputFileError` naming ``path`` and the limit ``model`` documents."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    limits = IMAGE_LIMITS[protocol]
    size = p.stat().st_size
    if size > limits.max_bytes:
        raise InputFileError(
            p, f"is {size / 1e6:.1f} MB; {model} takes first frames of at most {limits.max_mb} MB"
        )
    try:
        with Image.open(p) as img:
            width, height = img.size
            transparent = img.mode in ("RGBA", "LA", "PA") or "transparency" in img.info
            kind = img.format
    except (UnidentifiedImageError, OSError) as exc:
        raise InputFileError(p, f"not a readable image ({exc})") from None
    lo, hi = limits.min_px, limits.max_px
    if not (lo <= width <= hi and lo <= height <= hi):
        raise InputFileError(p, f"is {width}×{height} px; {model} takes {lo}-{hi} px for width and height")
    aspect = max(width, height) / min(width, height)
    if limits.max_aspect is not None and aspect > limits.max_aspect:
        raise InputFileError(
            p,
            f"has aspect ratio {aspect:.1f}:1; {model} takes 1:{limits.max_aspect:g} "
            f"to {limits.max_aspect:g}:1",
        )
    if kind == "PNG" and transparent:
        raise InputFileError(
            p, f"is a PNG with a transparency channel, which {model} does not take; save it as RGB"
        )
