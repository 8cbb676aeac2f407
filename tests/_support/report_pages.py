"""Helpers for the report tests: read a page's data-key values, and a PNG's size and contrast."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np


class DataKeys(HTMLParser):
    """Text and data-value of every element with a data-key attribute."""

    def __init__(self):
        super().__init__()
        self.values: dict[str, dict] = {}
        self._stack: list[str | None] = []
        self.images: list[str] = []
        self.scripts = 0
        self.links: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a.get("src", ""))
        if tag == "script":
            self.scripts += 1
        for name in ("src", "href"):
            if name in a:
                self.links.append((tag, a[name]))
        if tag in ("img", "meta", "br", "link", "input"):
            return
        key = a.get("data-key")
        if key is not None:
            self.values[key] = {"text": "", "value": a.get("data-value")}
        self._stack.append(key)

    def handle_endtag(self, tag):
        if tag in ("img", "meta", "br", "link", "input"):
            return
        if self._stack:
            self._stack.pop()

    def handle_data(self, data):
        for key in self._stack:
            if key is not None:
                self.values[key]["text"] += data


def parse_page(path: Path) -> DataKeys:
    p = DataKeys()
    p.feed(Path(path).read_text(encoding="utf-8"))
    return p


def png_stats(path_or_bytes) -> tuple[tuple[int, int], float]:
    """(width, height) and the grey-level std (0-255) of a PNG."""
    import io

    from PIL import Image
    src = io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, (bytes, bytearray)) else path_or_bytes
    with Image.open(src) as im:
        im.load()
        grey = np.asarray(im.convert("L"), dtype=np.float64)
        return im.size, float(grey.std())
