"""Where each view of a blueprint lands on a screenshot of the web viewer, and whether it shows data there.

Used by ``benchmarks/viewer_check.py`` (``make viewer-check``), which drives headless Chromium. The layout
follows egui_tiles as rerun uses it: a linear container splits its length by its shares (less a gap between
children), a grid gives equal cells, a tab container shows its first child below a tab bar, and a view's
content sits below its title bar. The viewer's own chrome (top bar, collapsed side panels, expanded time
panel) is measured once for a window size and stated in :class:`Chrome`. The pixel tests per view kind are
described in ``docs/viewer.md``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    def inset(self, left: float, top: float, right: float, bottom: float) -> Rect:
        return Rect(self.x0 + left, self.y0 + top, self.x1 - right, self.y1 - bottom)


@dataclass(frozen=True)
class Chrome:
    """Pixels of the viewer around the viewport (1920 x 1080 window, side panels collapsed)."""

    top: float = 30.0  # the top bar
    bottom: float = 150.0  # the expanded time panel
    left: float = 0.0  # the collapsed blueprint panel
    right: float = 0.0  # the collapsed selection panel
    gap: float = 2.0  # between tiles
    title: float = 24.0  # a view's title bar, a tab container's tab bar


@dataclass(frozen=True)
class PlacedView:
    """A visible view: its name, kind (``class_identifier``: TimeSeries, 2D, 3D, TextDocument), contents and rect."""

    name: str
    kind: str
    contents: tuple[str, ...]
    rect: Rect  # the whole tile, title bar included
    content: Rect  # below the title bar


def _split(length: float, shares: list[float] | None, n: int, gap: float) -> list[tuple[float, float]]:
    shares = list(shares) if shares else [1.0] * n
    total = sum(shares)
    free = length - gap * (n - 1)
    out, at = [], 0.0
    for s in shares:
        size = free * s / total
        out.append((at, at + size))
        at += size + gap
    return out


def place(blueprint, width: int, height: int, chrome: Chrome = Chrome()) -> list[PlacedView]:
    """The visible views of ``blueprint`` (a ``rerun.blueprint.Blueprint``) in a ``width`` x ``height`` window."""
    viewport = Rect(chrome.left, chrome.top, width - chrome.right, height - chrome.bottom)
    return list(_place(blueprint.root_container, viewport, chrome))


def _place(node, rect: Rect, chrome: Chrome) -> Iterator[PlacedView]:
    kind = getattr(node, "kind", None)
    if kind is None:  # a view
        contents = node.contents if isinstance(node.contents, list | tuple) else [node.contents]
        yield PlacedView(node.name or "", node.class_identifier, tuple(str(c) for c in contents), rect,
                         rect.inset(0, chrome.title, 0, 0))
        return
    children = list(node.contents)
    name = getattr(kind, "name", str(kind))
    if name == "Tabs":
        yield from _place(children[0], rect.inset(0, chrome.title, 0, 0), chrome)
    elif name == "Horizontal":
        for (a, b), child in zip(_split(rect.width, node.column_shares, len(children), chrome.gap), children,
                                 strict=True):
            yield from _place(child, Rect(rect.x0 + a, rect.y0, rect.x0 + b, rect.y1), chrome)
    elif name == "Vertical":
        for (a, b), child in zip(_split(rect.height, node.row_shares, len(children), chrome.gap), children,
                                 strict=True):
            yield from _place(child, Rect(rect.x0, rect.y0 + a, rect.x1, rect.y0 + b), chrome)
    elif name == "Grid":
        cols = node.grid_columns or int(np.ceil(np.sqrt(len(children))))
        rows = int(np.ceil(len(children) / cols))
        xs, ys = _split(rect.width, None, cols, chrome.gap), _split(rect.height, None, rows, chrome.gap)
        for i, child in enumerate(children):
            (a, b), (c, d) = xs[i % cols], ys[i // cols]
            yield from _place(child, Rect(rect.x0 + a, rect.y0 + c, rect.x0 + b, rect.y0 + d), chrome)
    else:
        raise ValueError(f"container kind {name!r}: not laid out by this check")


# ── does a view show data? ───────────────────────────────────────────────────────────────────────────

#: minimum share of "ink" pixels in a view's inner region, per view kind (see ``docs/viewer.md``)
THRESHOLDS = {"TimeSeries": 0.004, "2D": 0.10, "3D": 0.02, "TextDocument": 0.01}


def chroma(pixels: np.ndarray) -> np.ndarray:
    """max - min over RGB: 0 for greys (the UI, grids, text), large for the data colours."""
    p = pixels[..., :3].astype(np.int16)
    return p.max(-1) - p.min(-1)


def ink(kind: str, pixels: np.ndarray) -> float:
    """The share of pixels in ``pixels`` (h, w, 3) that only data draws, for a view of ``kind``.

    TimeSeries: strongly coloured pixels (series colours; the UI, grid, axes and text are grey). 2D (the
    spectrograms): dark or coloured pixels (Inferno; the empty view is pale grey). 3D: dark or strongly
    coloured pixels (robot, table, contacts; the empty 3D background is a pale gradient). TextDocument:
    pixels far from the panel's background (text).
    """
    if pixels.size == 0:
        return 0.0
    c = chroma(pixels)
    if kind == "TimeSeries":
        return float(np.mean(c >= 70))
    lum = pixels[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    if kind == "2D":  # Inferno runs from black through purple to yellow: dark or coloured
        return float(np.mean((c >= 25) | (lum < 60)))
    if kind == "3D":
        return float(np.mean((c >= 90) | (lum < 90)))
    background = np.median(lum)
    return float(np.mean(np.abs(lum - background) > 80))


def region(image: np.ndarray, rect: Rect, margin: float = 0.08) -> np.ndarray:
    """The inner part of ``rect`` in ``image`` (h, w, 3): ``margin`` of its size cut from every side, so that
    borders, tab bars and tick labels are left out."""
    mx, my = rect.width * margin, rect.height * margin
    r = rect.inset(mx, my, mx, my)
    h, w = image.shape[:2]
    x0, x1 = int(np.clip(r.x0, 0, w)), int(np.clip(r.x1, 0, w))
    y0, y1 = int(np.clip(r.y0, 0, h)), int(np.clip(r.y1, 0, h))
    return image[y0:y1, x0:x1]


@dataclass(frozen=True)
class ViewVerdict:
    view: PlacedView
    ink: float
    threshold: float

    @property
    def shows_data(self) -> bool:
        return self.ink >= self.threshold


def judge(image: np.ndarray, views: list[PlacedView]) -> list[ViewVerdict]:
    """Each placed view's ink share in ``image`` against its kind's threshold."""
    out = []
    for v in views:
        out.append(ViewVerdict(v, ink(v.kind, region(image, v.content)), THRESHOLDS.get(v.kind, 0.01)))
    return out
