"""YOLO on a tracking window: between frames at 15 Hz the car moves a few pixels, so the next
frame is segmented on a square crop around the last detection at a smaller input size (e.g.
320² instead of 640×384: 2.4× fewer pixels at the same pixel scale), with a full-frame search
when the window finds nothing, when the mask touches the window's edge (the car may go on
outside it), when there is no last detection (first frame, after a loss) or when the window
would be as large as the frame. A search that follows a detection keeps the instance nearest
the last box (:func:`nser.perception.yolo.pick_instance`), not the most confident one.

The window's result is mapped back to the frame exactly: its mask is pasted at the window's
offset into an all-background frame mask, its polygon shifted by the offset; nothing is resized
(the crop is square and goes to a square network input). The mask refinement runs on the crop,
whose image around the car is the frame's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from nser.core.errors import ConfigError


@dataclass(frozen=True)
class Window:
    """A square crop of the frame: ``rgb[y0:y0 + side, x0:x0 + side]``."""

    x0: int
    y0: int
    side: int

    def crop(self, img: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(
            img[self.y0 : self.y0 + self.side, self.x0 : self.x0 + self.side]
        )


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of a mask's pixels, x1 / y1 exclusive; None when it is empty."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def window_for(
    box: tuple[int, int, int, int], frame_hw: tuple[int, int], side: int, margin: float
) -> Window | None:
    """The square window around ``box``: ``side`` pixels, or the box's long side plus
    ``margin`` of it on each side when larger; shifted to lie inside the frame. None when it
    would be as large as the frame's short side (search the frame)."""
    h, w = frame_hw
    x0, y0, x1, y1 = box
    need = math.ceil(max(x1 - x0, y1 - y0) * (1.0 + 2.0 * margin))
    s = max(int(side), need)
    if s >= min(h, w):
        return None
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    wx = int(min(max(round(cx - s / 2.0), 0), w - s))
    wy = int(min(max(round(cy - s / 2.0), 0), h - s))
    return Window(wx, wy, s)


def touches_edge(
    box: tuple[int, int, int, int], win: Window, frame_hw: tuple[int, int], edge_px: int
) -> bool:
    """Whether a box (window coordinates) comes within ``edge_px`` of a window side that is
    not also a side of the frame (there the car may continue outside the window)."""
    h, w = frame_hw
    x0, y0, x1, y1 = box
    s = win.side
    return (
        (win.x0 > 0 and x0 <= edge_px)
        or (win.y0 > 0 and y0 <= edge_px)
        or (win.x0 + s < w and x1 >= s - edge_px)
        or (win.y0 + s < h and y1 >= s - edge_px)
    )


def paste(seg, win: Window, frame_hw: tuple[int, int]):
    """A window's :class:`~nser.perception.yolo.Segmentation` in frame coordinates."""

    def full(m: np.ndarray | None) -> np.ndarray | None:
        if m is None:
            return None
        out = np.zeros(frame_hw, m.dtype)
        out[win.y0 : win.y0 + win.side, win.x0 : win.x0 + win.side] = m
        return out

    poly = np.asarray(seg.polygon, float).reshape(-1, 2) + (win.x0, win.y0)
    return replace(seg, mask=full(seg.mask), polygon=poly, raw_mask=full(seg.raw_mask))


SERVED_PATHS = ("window", "search_near", "search")
"""How a frame was segmented: on the window; by the full-frame search told the last box (it
keeps the instance nearest it); by the full-frame search with no last box (first frame, after
a loss: the most confident instance)."""


class WindowedSegmenter:
    """``search`` (the full-frame segmenter, called as ``search(rgb, near=last box or None)``)
    and ``track`` (the same network at the window's input size) as one segmenter: frame →
    Segmentation or None, like each of them.

    ``side``: the window's side in frame pixels (keep the search's pixel scale: the track input
    size × max(H, W) / the search input size); ``margin``: room round the last box, as a
    fraction of its long side; ``edge_px``: a mask this close to an inner window side sends
    the frame to the full search. ``hits`` / ``searches`` count how each frame was served;
    ``served`` names the last frame's path (one of :data:`SERVED_PATHS`).
    """

    def __init__(
        self,
        search: Callable,
        track: Callable,
        side: int,
        margin: float = 0.25,
        edge_px: int = 2,
    ) -> None:
        if int(side) < 8 or not 0.0 <= float(margin) <= 2.0 or int(edge_px) < 0:
            raise ConfigError(
                f"perception.window: side={side} (≥ 8 px), margin={margin} (0–2) and "
                f"edge_px={edge_px} (≥ 0) are out of range."
            )
        self.search, self.track = search, track
        self.side, self.margin, self.edge_px = int(side), float(margin), int(edge_px)
        self.box: tuple[int, int, int, int] | None = None
        self.window: Window | None = None  # the window of the last frame (None: full frame)
        self.hits = self.searches = 0
        self.served: str | None = None

    def reset(self) -> None:
        self.box, self.window, self.served = None, None, None

    def _in_window(self, rgb: np.ndarray):
        hw = rgb.shape[:2]
        win = window_for(self.box, hw, self.side, self.margin) if self.box else None
        if win is None:
            return None
        self.window = win
        seg = self.track(win.crop(rgb))
        box = mask_box(seg.mask) if seg is not None else None
        if box is None or touches_edge(box, win, hw, self.edge_px):
            return None
        x0, y0, x1, y1 = box
        self.box = (x0 + win.x0, y0 + win.y0, x1 + win.x0, y1 + win.y0)
        return paste(seg, win, hw)

    def __call__(self, rgb: np.ndarray, view=None):
        """The car in ``rgb`` (``view``: the frame's camera, for the search's size prior)."""
        seg = self._in_window(rgb)
        if seg is not None:
            self.hits += 1
            self.served = "window"
            return seg
        self.window = None
        self.searches += 1
        self.served = "search" if self.box is None else "search_near"
        seg = self.search(rgb, near=self.box, **({"view": view} if view is not None else {}))
        self.box = mask_box(seg.mask) if seg is not None else None
        return seg
