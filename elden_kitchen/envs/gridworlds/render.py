"""A tiny NumPy painter for the grid worlds' rgb_array frames (no display, no extra dependency)."""

from __future__ import annotations

import numpy as np

CELL_PIXELS = 16
Color = tuple[int, int, int]

BACKGROUND: Color = (236, 233, 222)
GRID_LINE: Color = (200, 196, 184)
AGENT_COLOR: Color = (210, 40, 40)


def _arrow(cell: int) -> np.ndarray:
    """(cell, cell) bool mask of a triangle pointing east."""
    v, u = np.mgrid[0:cell, 0:cell] / (cell - 1)
    return (u >= 0.15) & (u <= 0.85) & (np.abs(v - 0.5) <= 0.4 * (0.85 - u) / 0.7)


class Canvas:
    """An (size·cell, size·cell, 3) uint8 image drawn cell by cell; y grows downwards."""

    def __init__(self, size: int, cell: int = CELL_PIXELS):
        self.size, self.cell = size, cell
        self.image = np.empty((size * cell, size * cell, 3), dtype=np.uint8)
        self.image[:] = BACKGROUND

    def _block(self, x: int, y: int, inset: int = 0) -> np.ndarray:
        c = self.cell
        return self.image[y * c + inset : (y + 1) * c - inset, x * c + inset : (x + 1) * c - inset]

    def fill(self, x: int, y: int, color: Color, inset: int = 1) -> None:
        self._block(x, y, inset)[:] = color

    def frame(self, x: int, y: int, color: Color, width: int = 2) -> None:
        """A square outline inside the cell (a status marker)."""
        b = self._block(x, y, 1)
        b[:width] = b[-width:] = b[:, :width] = b[:, -width:] = color

    def item(self, x: int, y: int, color: Color, corner: int) -> None:
        """A small square in one corner (0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right), so
        several items in one cell stay visible."""
        c, q = self.cell, self.cell // 2
        top, left = y * c + (corner // 2) * q, x * c + (corner % 2) * q
        self.image[top + 2 : top + q - 1, left + 2 : left + q - 1] = color

    def agent(self, x: int, y: int, direction: int) -> None:
        mask = np.rot90(_arrow(self.cell), k=(4 - direction) % 4)
        self._block(x, y)[mask] = AGENT_COLOR

    def finish(self) -> np.ndarray:
        c = self.cell
        self.image[::c, :] = GRID_LINE
        self.image[:, ::c] = GRID_LINE
        return self.image
