"""The pieces of ``make viewer-check`` that need no browser: view placement, the empty-view test on a real
screenshot, and the skip path on a machine without Chromium."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from vibeact.viz import viewcheck
from vibeact.viz.layout import blueprint

REPO = Path(__file__).resolve().parents[2]
IMAGES = REPO / "docs" / "images"


def _script():
    spec = importlib.util.spec_from_file_location("viewer_check_script", REPO / "scripts" / "viewer_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_place_splits_by_shares_with_gaps_and_title_bars():
    import rerun.blueprint as rrb

    chrome = viewcheck.Chrome(top=10, bottom=20, left=0, right=0, gap=2, title=5)
    bp = rrb.Blueprint(rrb.Horizontal(rrb.TimeSeriesView(name="a"), rrb.Vertical(
        rrb.TextDocumentView(name="b"), rrb.Tabs(rrb.Spatial2DView(name="c"), rrb.Spatial2DView(name="d"))),
        column_shares=[1, 3]))
    views = {v.name: v for v in viewcheck.place(bp, 402, 130, chrome)}
    assert set(views) == {"a", "b", "c"}  # a tab container shows its first page only
    # by hand: 402 px less one 2 px gap = 400, split 1:3; 100 px of height less a gap, split in halves
    assert (views["a"].rect.x0, views["a"].rect.x1) == (0, 100)
    assert (views["b"].rect.x0, views["b"].rect.x1) == (102, 402)
    assert (views["b"].rect.y0, views["b"].rect.y1) == (10, 59) and views["b"].content.y0 == 15
    assert (views["c"].rect.y0, views["c"].content.y0) == (61 + 5, 61 + 5 + 5)  # tab bar, then title bar


def test_the_default_layout_places_every_visible_view_inside_the_window():
    views = viewcheck.place(blueprint(), 1920, 1080)
    kinds = [v.kind for v in views]
    # 3D, text, arm + hand joints (first tab each), 4 audio, 8 spectrograms, 4 finger plots of the first tab
    assert kinds.count("3D") == 1 and kinds.count("TextDocument") == 1 and kinds.count("2D") == 8
    assert kinds.count("TimeSeries") == 2 + 4 + 4
    for v in views:
        assert 0 <= v.rect.x0 < v.rect.x1 <= 1920 and 0 <= v.rect.y0 < v.content.y0 < v.rect.y1 <= 1080, v.name
    for i, a in enumerate(views):  # no two views overlap
        for b in views[i + 1:]:
            assert a.rect.x1 <= b.rect.x0 or b.rect.x1 <= a.rect.x0 or a.rect.y1 <= b.rect.y0 \
                or b.rect.y1 <= a.rect.y0, (a.name, b.name)


# Regions of the committed "before" screenshot, read off the image by eye as fractions of its size: in the
# old layout the audio views were empty (their filter matched nothing); labels, spectrograms and the 3D
# scene showed data.
BEFORE_REGIONS = {
    "audio index (empty)": ("TimeSeries", (0.482, 0.060, 0.650, 0.210), False),
    "audio ring (empty)": ("TimeSeries", (0.482, 0.480, 0.650, 0.620), False),
    "slip labels": ("TimeSeries", (0.675, 0.555, 0.840, 0.615), True),
    "joint state": ("TimeSeries", (0.170, 0.690, 0.470, 0.830), True),
    "spectrogram thumb-1": ("2D", (0.688, 0.255, 0.720, 0.295), True),
    "3D clone": ("3D", (0.110, 0.070, 0.470, 0.630), True),
}


@pytest.mark.parametrize("name", sorted(BEFORE_REGIONS))
def test_ink_tells_empty_views_from_views_with_data_on_a_real_screenshot(name):
    from PIL import Image

    kind, (x0, y0, x1, y1), has_data = BEFORE_REGIONS[name]
    image = np.asarray(Image.open(IMAGES / "viewer_before_default.png").convert("RGB"))
    h, w = image.shape[:2]
    crop = image[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]
    assert crop.size
    assert (viewcheck.ink(kind, crop) >= viewcheck.THRESHOLDS[kind]) == has_data


def test_ink_of_a_blank_region_is_zero():
    blank = np.full((50, 80, 3), 246, dtype=np.uint8)
    assert all(viewcheck.ink(kind, blank) == 0.0 for kind in ("TimeSeries", "2D", "3D", "TextDocument"))


def test_viewer_check_skips_without_a_browser(monkeypatch, tmp_path, capsys):
    script = _script()
    monkeypatch.setenv("PATH", str(tmp_path))  # no chromium, no apt-get
    assert script.main(["--no-install", "--out", str(tmp_path / "out")]) == 0
    assert "viewer-check skipped: no Chromium on PATH and --no-install given" in capsys.readouterr().out
    assert script.main(["--out", str(tmp_path / "out")]) == 0
    assert "viewer-check skipped: no Chromium on PATH and no apt-get to install it" in capsys.readouterr().out
    (tmp_path / "apt-get").write_text("#!/bin/sh\nexit 1\n")
    (tmp_path / "apt-get").chmod(0o755)
    monkeypatch.setattr(script.os, "geteuid", lambda: 1000)
    assert script.main(["--out", str(tmp_path / "out")]) == 0
    assert "not root" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()  # a skipped check writes nothing
