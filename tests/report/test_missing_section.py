"""A report section that cannot be drawn: marked missing in the page, one line on stderr, the verdict stands.

The trigger is a scenario the H_m-vs-H_M comparison needs that cannot be found; ``drivesynth verify``
still prints its verdict table, writes the whole folder and exits 0 / 1 by the verdict, not 2.
"""

from __future__ import annotations

import json

import pytest
from test_regress import CAMPAIGN

from drivesynth.base.errors import SpecError
from drivesynth.cli import main
from drivesynth.verify import evidence


@pytest.mark.parametrize("gain", [4.0, -3.0])         # a good damper (exit 0), a destabilising one (exit 1)
def test_comparison_scenario_not_found(tmp_path, capsys, monkeypatch, gain):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))          # no comparison cached
    monkeypatch.setattr(evidence, "SCENARIOS", (*evidence.SCENARIOS[:1], "no_such_scenario"))
    camp = tmp_path / "tiny.toml"
    camp.write_text(CAMPAIGN.format(gain=gain))
    out = tmp_path / "out"
    rc = main(["verify", str(camp), "--out", str(out), "--workers", "1"])
    said, err = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert rc == (0 if summary["verdict"] == "pass" else 1)
    assert rc == (0 if gain > 0 else 1)
    assert "requirement" in said and "verdict" in said and ("PASS:" in said or "FAIL:" in said)
    assert f"wrote {out / 'index.html'}" in said
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("drivesynth: warning: report section '6. Reduced model H_m against the detailed "
                               "model H_M' not drawn (") and "no_such_scenario" in lines[0], lines[0]
    assert lines[0].endswith(f"marked missing in {out / 'index.html'}")
    text = (out / "index.html").read_text(encoding="utf-8")
    hm = text[text.index('<h2 id="hm">'):text.index('<h2 id="energy">')]
    assert "This section is missing: it could not be drawn (" in hm and "no_such_scenario" in hm
    for section in ('<h2 id="what">', '<h2 id="req">', '<h2 id="dist">', '<h2 id="worst">', '<h2 id="backlash">',
                    '<h2 id="energy">'):
        after = text[text.index(section):][:400]
        assert "This section is missing" not in after, section
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]      # nothing staged or kept

    # drawn again on its own: written, exit 0, the same line
    assert main(["report", str(out), "--workers", "1"]) == 0
    said, err = capsys.readouterr()
    assert err.strip().splitlines() == [lines[0]] and f"wrote {out / 'index.html'}" in said


def test_any_section_that_raises_is_marked(tmp_path, capsys, monkeypatch):
    from drivesynth.report import html

    camp = tmp_path / "tiny.toml"
    camp.write_text(CAMPAIGN.format(gain=4.0))
    out = tmp_path / "out"
    assert main(["verify", str(camp), "--out", str(out), "--workers", "1", "--no-report"]) == 0
    capsys.readouterr()

    def broken(*a, **k):
        raise SpecError("specs/x.toml: a.b: broken; fix: mend it")

    monkeypatch.setattr(html, "section_distributions", broken)
    monkeypatch.setattr(html, "section_worst", broken)
    assert main(["report", str(out), "--workers", "1", "--no-compare"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"drivesynth: warning: report sections '3. Distribution of every index per scenario class' and "
                   "'4. Worst cases: time traces' and '5. Backlash crossings of the worst cases' not drawn "
                   f"(specs/x.toml: a.b: broken; fix: mend it); marked missing in {out / 'index.html'}"], err
    text = (out / "index.html").read_text(encoding="utf-8")
    assert text.count("This section is missing") == 3 and '<h2 id="energy">7. Energy residuals</h2>' in text
