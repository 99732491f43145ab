"""Cube colours: far apart in hue so a rendered pixel is unambiguous."""

from __future__ import annotations

PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.1, 0.1),
    "green": (0.1, 0.75, 0.15),
    "blue": (0.1, 0.2, 0.9),
    "yellow": (0.9, 0.85, 0.1),
    "cyan": (0.1, 0.8, 0.85),
    "magenta": (0.85, 0.15, 0.8),
}


# Colours a stack_dist instruction may name; distractors may take any palette colour.
TARGET_COLOURS = ("red", "green", "blue", "yellow")


def rgba(name: str) -> tuple[float, float, float, float]:
    """The opaque RGBA of palette colour ``name``."""
    r, g, b = PALETTE[name]
    return (r, g, b, 1.0)
