"""Small HTML pieces of the report: escaping, number formatting, anchors, embedded figures, the style sheet."""

from __future__ import annotations

import hashlib
import html
import json
import math
from pathlib import Path

__all__ = ["CSS", "anchor", "esc", "figure", "fmt", "num", "sha256"]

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
nav a{margin-right:14px} div.wide{overflow-x:auto}
td .cx{white-space:normal;word-break:break-all;text-align:left;font-size:11px;min-width:12em}
div.fig{position:relative;width:100%;margin:4px 0 10px} div.fig canvas{display:block}
div.fig .cur{position:absolute;width:1px;background:rgba(0,0,0,.5);pointer-events:none;display:none}
div.fig .readout{font-size:11px;color:#333;min-height:15px;font-family:DejaVu Sans Mono,monospace;white-space:normal}
"""


def figure(spec: dict, alt: str, width: str = "100%") -> str:
    """A figure the page's script draws (:mod:`drivesynth.report.script`): its spec embedded as JSON.

    Parameters
    ----------
    spec : dict
        A figure spec of :mod:`drivesynth.report.figures` (finite numbers only).
    alt : str
        What the figure shows (its accessible name).
    width : str
        Its CSS max-width.

    Returns
    -------
    str
        A ``<div class="fig">`` holding a ``<script type="application/json">`` with the spec.
    """
    data = json.dumps(spec, separators=(",", ":"), allow_nan=False, ensure_ascii=False).replace("<", "\\u003c")
    return (f'<div class="fig" role="img" aria-label="{html.escape(alt)}" style="max-width:{width}">'
            f'<script type="application/json">{data}</script></div>')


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
