"""Small HTML pieces of the report: escaping, number formatting, anchors, embedded images, the style sheet."""

from __future__ import annotations

import hashlib
import html
import math
from pathlib import Path

__all__ = ["CSS", "anchor", "esc", "fmt", "img", "num", "sha256"]

CSS = """
body{font-family:DejaVu Sans,Arial,sans-serif;margin:24px auto;max-width:1300px;color:#222;line-height:1.4}
h1{font-size:26px;margin-bottom:4px} h2{border-bottom:2px solid #ccc;padding-bottom:3px;margin-top:36px}
h3{margin-bottom:4px}
p.explain{color:#444;background:#f4f6f8;border-left:4px solid #9ab;padding:6px 10px;margin:6px 0 12px}
table{border-collapse:collapse;margin:8px 0;font-size:13px} th,td{border:1px solid #ccc;padding:3px 7px;text-align:left}
th{background:#eef1f4} td.num{white-space:nowrap;text-align:right;font-family:DejaVu Sans Mono,monospace}
.pass{background:#dff3df;font-weight:bold;color:#185018} .fail{background:#f8d7d7;font-weight:bold;color:#801818}
.no_cases{background:#eee} .badge{display:inline-block;padding:2px 10px;border-radius:4px;font-size:18px}
code{background:#f0f0f0;padding:0 3px;font-size:12px} .small{font-size:12px;color:#555}
nav a{margin-right:14px}
"""


def img(b64: str, alt: str, width: str = "100%") -> str:
    """An ``<img>`` of a base64 PNG, embedded as a ``data:`` URI (``width``: its CSS max-width)."""
    return f'<img alt="{html.escape(alt)}" style="max-width:{width}" src="data:image/png;base64,{b64}">'


def esc(x) -> str:
    """``str(x)`` escaped for HTML."""
    return html.escape(str(x))


def fmt(v, nd=4) -> str:
    """A value as the report prints it: ``nd`` significant digits for a float, "–" for None, "nan"."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{nd}g}"
    return str(v)


def sha256(path) -> str:
    """The sha256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def anchor(case_id: str) -> str:
    """The HTML id of a case's section (``case-`` and the id with every non-alphanumeric as ``-``)."""
    return "case-" + "".join(c if c.isalnum() else "-" for c in str(case_id))


def num(x) -> float:
    """``float(x)``, NaN for what is not a number (an empty CSV cell, None)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan
