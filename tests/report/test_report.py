"""drivesynth report: a self-contained index.html, written atomically, and run at the end of verify."""

from __future__ import annotations

import re

import pytest
from test_regress import CAMPAIGN

from drivesynth.cli import main as report_main
from drivesynth.cli import main as verify_main
from drivesynth.report import html as report_html
from drivesynth.report.markup import anchor as report_anchor


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    camp = d / "tiny.toml"
    camp.write_text(CAMPAIGN.format(gain=4.0))
    out = d / "out"
    # verify writes the report at its end
    assert verify_main(["verify", str(camp), "--out", str(out), "--workers", "1"]) == 0
    return camp, out


def test_verify_writes_index_html(verified):
    _, out = verified
    assert {"index.html", "summary.json", "indices.csv"} <= {p.name for p in out.iterdir()}
    assert not [p for p in out.iterdir() if p.name.startswith(".")]     # no temporary file left


def test_report_contents(verified):
    import json

    _, out = verified
    text = (out / "index.html").read_text(encoding="utf-8")
    summary = json.loads((out / "summary.json").read_text())
    for r in summary["requirements"]:
        assert f'id="req-{r["id"]}"' in text, r["id"]
        if r["worst_case"]:
            anchor = report_anchor(r["worst_case"]["case_id"])
            assert f'href="#{anchor}"' in text and f'id="{anchor}"' in text
    for section in ("What was verified", "Requirements", "Distribution of every index", "Worst cases",
                    "Backlash crossings", "H_m against", "Energy residuals"):
        assert section in text, section
    assert summary["campaign"]["vehicle"]["spec_hash"] in text
    # the per-controller table: one column per controller of the campaign
    assert "Per controller" in text
    head = re.search(r"<h3>Per controller</h3>.*?<tr>(.*?)</tr>", text, re.S).group(1)
    assert re.findall(r"<th>([^<]*)</th>", head)[1:] == sorted(summary["by_controller"])
    assert "drivesynth version" in text
    # self-contained: nothing from the network, every image embedded
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text, re.I)
    assert "http://" not in text and "https://" not in text
    imgs = re.findall(r"<img[^>]*src=\"([^\"]*)\"", text)
    assert imgs and all(s.startswith("data:image/png;base64,") for s in imgs)
    assert "<script" not in text and "<link" not in text


def test_failed_report_leaves_previous_file(verified, monkeypatch):
    _, out = verified
    p = out / "index.html"
    p.write_text("previous report")

    def boom(*a, **k):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(report_html, "section_energy", boom)
    with pytest.raises(RuntimeError):
        report_html.write_report(out, compare_models=False)
    assert p.read_text() == "previous report"
    assert not [q for q in out.iterdir() if q.name.startswith(".")]


def test_interrupted_write_leaves_previous_file(verified, monkeypatch):
    import os

    _, out = verified
    p = out / "index.html"
    p.write_text("previous report")

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        report_html.write_report(out, compare_models=False)
    monkeypatch.undo()
    assert p.read_text() == "previous report"
    assert not [q for q in out.iterdir() if q.name.startswith(".")]


def test_report_cli(verified, capsys):
    _, out = verified
    assert report_main(["report", str(out), "--no-compare"]) == 0
    assert "index.html" in capsys.readouterr().out
    assert (out / "index.html").read_text().startswith("<!DOCTYPE html>")


def test_report_bad_input(tmp_path, capsys):
    assert report_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json" in err[0] and "fix:" in err[0]
    assert report_main(["report", str(tmp_path / "nope")]) == 2


def test_report_is_the_same_drawn_by_one_or_two_processes(verified):
    """The figures may be drawn by a process pool: the report's text does not depend on it (but for the
    footer's own timing)."""
    _, out = verified
    one = report_html.build_report(out, compare_models=False, workers=1)
    two = report_html.build_report(out, compare_models=False, workers=2)
    strip = lambda s: re.sub(r"report \d+\.\d s\)", "report - s)", s)  # noqa: E731
    assert strip(one) == strip(two)
    assert one.count("<img") >= 3
