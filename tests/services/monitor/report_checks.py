"""Checks of a built report shared by test_report.py (synthetic run) and test_flight_evidence.py (a real flight)."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import cv2
import numpy as np

from services.monitor.report import flatten

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _ReportParser(HTMLParser):
    """Collects the metrics rows (data-key -> data-value), the images and every external reference of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.values: dict[str, str] = {}
        self.images: list[str] = []
        self.external: list[str] = []
        self._key: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        attributes = dict(attrs)
        if tag == "tr" and "data-key" in attributes:
            self._key = attributes["data-key"]
        if tag == "td" and self._key is not None and "data-value" in attributes:
            self.values[self._key] = attributes["data-value"] or ""
            self._key = None
        if tag == "img":
            self.images.append(attributes.get("src") or "")
        for name in ("src", "href"):
            value = attributes.get(name) or ""
            if tag in ("script", "link", "img", "iframe") and value and not value.startswith("data:"):
                self.external.append(value)


def parse_report(html_text: str) -> _ReportParser:
    parser = _ReportParser()
    parser.feed(html_text)
    return parser


def assert_metrics_table_matches(html_text: str, metrics: dict) -> None:
    """Every number of metrics.json is in the table with exactly its value."""
    shown = parse_report(html_text).values
    numbers = {key: value for key, value in flatten(metrics)
               if isinstance(value, (int, float)) and not isinstance(value, bool)}
    assert numbers, "metrics.json holds no numbers"
    missing = sorted(set(numbers) - set(shown))
    assert not missing, f"metrics missing from the table: {missing}"
    for key, value in numbers.items():
        assert json.loads(shown[key]) == value, f"{key}: table says {shown[key]}, metrics.json {value}"


def assert_png(data: bytes, what: str) -> None:
    assert data.startswith(PNG_MAGIC), f"{what} is not a PNG"
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 400, f"{what}: {None if image is None else image.shape}"
    assert image.std() > 5, f"{what} is blank"
