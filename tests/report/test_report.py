"""drivesynth report: a self-contained index.html, written atomically, and run at the end of verify.

The figures are data the page's own script draws: the tests read that data back and check it against
indices.csv and the replayed simulations.
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest
from test_regress import CAMPAIGN

from drivesynth.cli import main as report_main
from drivesynth.cli import main as verify_main
from drivesynth.report import html as report_html
from drivesynth.report.figures import box_stats, decode, encode
from drivesynth.report.markup import anchor as report_anchor
from drivesynth.report.pool import fork_pool, submitter
from drivesynth.report.sections import section_requirements
from drivesynth.spec import load_campaign
from drivesynth.verify.agreement import compare
from drivesynth.verify.evidence import AGREEMENT_CACHE_MAX, agreement_key, case_evidence, model_agreement, worst_cases
from drivesynth.verify.run import read_indices_csv

FIG = re.compile(r'<div class="fig" role="img" aria-label="([^"]*)"[^>]*><script type="application/json">(.*?)'
                 r"</script></div>", re.S)


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    camp = d / "tiny.toml"
    camp.write_text(CAMPAIGN.format(gain=4.0))
    out = d / "out"
    cache = d / "cache"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(cache))
        # verify writes the report at its end (and runs the H_m comparison: nothing is cached yet)
        assert verify_main(["verify", str(camp), "--out", str(out), "--workers", "1"]) == 0
    return camp, out, cache


def figures(text) -> dict:
    """alt text -> figure spec of every figure of a page."""
    return {alt: json.loads(data) for alt, data in FIG.findall(text)}


def test_verify_writes_index_html(verified):
    _, out, _ = verified
    assert {"index.html", "summary.json", "indices.csv"} <= {p.name for p in out.iterdir()}
    assert not [p for p in out.iterdir() if p.name.startswith(".")]     # no temporary file left


def test_report_contents(verified):
    _, out, _ = verified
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
    # self-contained: nothing from the network, no file beside it; one inline script draws the figures
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text, re.I)
    assert "http://" not in text and "https://" not in text
    assert "<link" not in text and "<img" not in text and not re.search(r"<script[^>]*\bsrc\b", text)
    scripts = re.findall(r"<script([^>]*)>", text)
    assert scripts.count("") == 1 and all(s == ' type="application/json"' for s in scripts if s)
    figs = figures(text)
    assert {f["kind"] for f in figs.values()} == {"box", "lines", "dots"}
    # a trace figure per worst case, a comparison figure per H_m-vs-H_M scenario, the energy residuals
    cases = worst_cases(summary)
    assert sorted(k[len("traces of "):] for k in figs if k.startswith("traces of ")) == sorted(cases)
    assert sum(k.startswith("H_m vs H_M on ") for k in figs) == 3
    assert "energy residuals" in figs


def test_box_plots_are_the_statistics_of_indices_csv(verified):
    _, out, _ = verified
    rows = read_indices_csv(out / "indices.csv")
    f = figures((out / "index.html").read_text(encoding="utf-8"))["distribution of peak_jerk"]
    assert f["kind"] == "box" and f["ylabel"] == "peak_jerk"
    n = 0
    for b in f["boxes"]:
        cls, ctrl = f["classes"][round(b["x"])], f["ctrls"][b["c"]]
        v = np.array([float(r["peak_jerk"]) for r in rows if r["class"] == cls and r["controller"] == ctrl])
        assert b["n"] == v.size
        assert [b["q1"], b["med"], b["q3"]] == pytest.approx(np.percentile(v, [25, 50, 75]), rel=1e-12)
        assert v.min() <= b["lo"] <= b["q1"] <= b["med"] <= b["q3"] <= b["hi"] <= v.max()
        n += b["n"]
    assert n == len(rows)       # every case in one box
    # the limit lines are the requirements on the index
    summary = json.loads((out / "summary.json").read_text())
    lims = sorted(r["threshold"] for r in summary["requirements"] if r["index"] == "peak_jerk")
    assert sorted(v for v, _ in f["limits"]) == lims


def test_box_stats_whiskers_and_outliers():
    s = box_stats([1.0, 2.0, 3.0, 4.0, 100.0])
    assert (s["q1"], s["med"], s["q3"]) == (2.0, 3.0, 4.0)
    assert (s["lo"], s["hi"], s["out"]) == (1.0, 4.0, [100.0])       # 100 > q3 + 1.5 IQR = 7


def test_trace_figure_carries_the_replayed_trace(verified):
    camp, out, _ = verified
    summary = json.loads((out / "summary.json").read_text())
    cid = next(iter(worst_cases(summary)))
    f = figures((out / "index.html").read_text(encoding="utf-8"))[f"traces of {cid}"]
    ev = case_evidence(load_campaign(camp), cid)
    acc = f["panels"][0]["series"][0]
    assert acc["label"] == "a_vehicle"
    a = ev.trace["a_vehicle"]
    assert acc["x"]["n"] == a.size and acc["x"]["x0"] == ev.trace.t[0]
    np.testing.assert_allclose(decode(acc["y"]), a, rtol=0, atol=np.ptp(a) / 65534 / 2 * (1 + 1e-9))
    back = f["panels"][-1]["series"][0]          # the backlash state: its change points
    assert back["label"] == "backlash" and back["y"][0] == ev.trace["backlash"][0]
    assert len(back["x"]) == 1 + np.count_nonzero(np.diff(ev.trace["backlash"]))
    assert f["vlines"] == [c.t_contact for c in ev.crossings]


def test_encode_round_trip_keeps_nan():
    y = np.array([0.0, 1.5, math.nan, -2.0, 3.25])
    back = decode(encode(y))
    assert math.isnan(back[2])
    np.testing.assert_allclose(back[[0, 1, 3, 4]], y[[0, 1, 3, 4]], atol=5.25 / 65534)


def test_page_script_parses_and_decodes_as_python_encodes(tmp_path):
    """The page's renderer is valid JavaScript and its decoder reads :func:`encode`'s bytes back (node)."""
    import shutil
    import subprocess

    from drivesynth.report.script import SCRIPT

    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    js = tmp_path / "render.js"
    js.write_text(SCRIPT)
    assert subprocess.run([node, "--check", str(js)], capture_output=True).returncode == 0
    y = np.array([0.0, 1.5, math.nan, -2.0, 3.25, 1e-3])
    dec = re.search(r"function decode\(e\) \{.*?\n\}", SCRIPT, re.S).group(0)
    prog = (dec.replace("function decode", "globalThis.decode = function") + ";\n"
            f"console.log(JSON.stringify(Array.from(decode({json.dumps(encode(y))})).map(v => isNaN(v) ? null : v)));")
    out = subprocess.run([node, "-e", prog], capture_output=True, text=True, check=True).stdout
    back = np.array([math.nan if v is None else v for v in json.loads(out)])
    np.testing.assert_array_equal(back, decode(encode(y)))


def test_agreement_cached_and_run_in_parts_is_the_comparison(verified, tmp_path):
    """The comparison run scenario by scenario on a pool, and read back from its cache, is compare()'s."""
    camp, out, cache = verified
    veh = load_campaign(camp).vehicle
    ref = compare(veh, keep_results=True)
    runs = ref.pop("_results")
    # a full cache folder (the oldest file goes) and a damaged file under this key (a miss, replaced)
    for i in range(AGREEMENT_CACHE_MAX):
        (tmp_path / f"old{i}.pkl").write_bytes(b"x")
        os.utime(tmp_path / f"old{i}.pkl", (1e9 + i, 1e9 + i))
    key_file = tmp_path / f"{agreement_key(veh)}.pkl"
    key_file.write_bytes(b"not a pickle")
    pool = fork_pool(2, 3)
    try:
        par = model_agreement(veh, submitter(pool), cache_dir=tmp_path)
    finally:
        if pool is not None:
            pool.shutdown()
    hit = model_agreement(veh, cache_dir=tmp_path)
    assert par.origin == "computed" and hit.origin == str(key_file)
    left = {p.name for p in tmp_path.iterdir()}
    assert len(left) == AGREEMENT_CACHE_MAX and key_file.name in left and "old0.pkl" not in left
    canon = lambda d: json.dumps(d, sort_keys=True, default=repr)  # noqa: E731
    for agr in (par, hit):
        assert canon(agr.figures) == canon(ref)
        assert list(agr.traces) == list(runs)
        for name, (hM, hm, ht) in agr.traces.items():
            for tr, res in zip((hM, hm, ht), runs[name]):
                np.testing.assert_array_equal(tr.t, res.t)
                np.testing.assert_array_equal(tr["engine_speed_rpm"], res["engine_speed_rpm"])
    # the verification's own run left its comparison in the cache it was given; the report reuses it
    assert [p.name for p in (cache / "drivesynth" / "agreement").iterdir()] == [f"{agreement_key(veh)}.pkl"]
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "The comparison was run for this report." in text
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(cache))
        again = report_html.build_report(out, workers=1)
    assert "The comparison was reused from" in again
    strip = lambda s: re.sub(r"The comparison was .*?</p>|report \d+\.\d s\)", "", s, flags=re.S)  # noqa: E731
    assert strip(again) == strip(text)


def test_agreement_key_follows_the_vehicle(verified):
    camp, _, _ = verified
    veh = load_campaign(camp).vehicle
    other = veh.model_copy_with({"body.M_v": veh.body.M_v + 100.0})
    assert agreement_key(veh) == agreement_key(load_campaign(camp).vehicle)
    assert agreement_key(other) != agreement_key(veh)


def _summary(**extra):
    """A summary.json as the requirements table reads it: two requirements, one worst case each."""
    reqs = []
    for rid, margin in (("peak_jerk", 5.0), ("impact_speed", 0.5)):
        r = {"id": rid, "description": f"{rid} limit", "index": rid, "sense": "max", "threshold": 10.0,
             "classes": ["tip_in"], "controllers": "closed_loop", "verdict": "pass", "n_cases": 4, "n_failed": 0,
             "worst_value": 10.0 - margin, "margin": margin, "p_violation_upper": 0.527,
             "worst_case": {"case_id": f"tips.0001.{rid}", "replay": f"drivesynth verify c.toml --case {rid}"}}
        reqs.append(r)
    s = {"campaign": {"name": "t"}, "requirements": reqs}
    s.update(extra)
    return s


def _table(html):
    heads = re.findall(r"<th>(.*?)</th>", re.search(r"<table>(.*?)</tr>", html, re.S).group(1))
    rows = {}
    for rid, cells in re.findall(r'<tr id="req-([^"]+)">(.*?)</tr>', html, re.S):
        rows[rid] = re.findall(r"<td[^>]*>(.*?)</td>", cells, re.S)
    return heads, rows


def test_requirements_table_without_search_has_no_search_columns():
    html = section_requirements(_summary())
    heads, rows = _table(html)
    assert heads[-1] == "worst case" and len(heads) == 12
    assert not any("search" in h or "sampling" in h for h in heads)
    assert all(len(c) == 12 for c in rows.values())
    assert "Worst-case search" not in html and "search runs" not in html


def test_requirements_table_shows_the_search():
    s = _summary(falsification={"method": "cmaes", "seed": 11, "budget": 40, "runs": 80, "n_targets": 2})
    s["requirements"][0].update(sampling_margin=0.5, search={"worst_margin": 0.125, "runs": 40, "violated": False,
                                                             "counterexamples": []})
    s["requirements"][1].update(sampling_margin=0.05, search={
        "worst_margin": -0.2, "runs": 37, "violated": True,
        "counterexamples": ["verification/counterexamples/impact_speed_1.toml"]})
    s["requirements"][1]["verdict"] = "fail"
    html = section_requirements(s)
    heads, rows = _table(html)
    i = heads.index("worst margin (sampling)")
    assert heads[i:i + 3] == ["worst margin (sampling)", "worst margin (search)", "search runs"]
    assert all(len(c) == 15 for c in rows.values())
    pj, imp = rows["peak_jerk"], rows["impact_speed"]
    assert (pj[i], pj[i + 1], pj[i + 2]) == ("0.5", "0.125", "40")
    assert imp[i] == "0.05" and imp[i + 2] == "37"
    assert imp[i + 1].startswith("-0.2 violated") and "verification/counterexamples/impact_speed_1.toml" in imp[i + 1]
    assert re.search(r'<td class="num fail">-0.2 violated', html)
    assert "Worst-case search: cmaes, seed 11, budget 40 runs per target, 80 runs over 2 targets." in html


def test_failed_report_leaves_previous_file(verified, monkeypatch):
    _, out, _ = verified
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
    _, out, _ = verified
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
    _, out, _ = verified
    assert report_main(["report", str(out), "--no-compare"]) == 0
    assert "index.html" in capsys.readouterr().out
    text = (out / "index.html").read_text()
    assert text.startswith("<!DOCTYPE html>") and "Left out (<code>--no-compare</code>)" in text


def test_report_bad_input(tmp_path, capsys):
    assert report_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json" in err[0] and "fix:" in err[0]
    assert report_main(["report", str(tmp_path / "nope")]) == 2


def test_report_is_the_same_drawn_by_one_or_two_processes(verified):
    """The replays may run on a process pool: the report's text does not depend on it (but for the
    footer's own timing)."""
    _, out, _ = verified
    one = report_html.build_report(out, compare_models=False, workers=1)
    two = report_html.build_report(out, compare_models=False, workers=2)
    strip = lambda s: re.sub(r"report \d+\.\d s\)", "report - s)", s)  # noqa: E731
    assert strip(one) == strip(two)
    assert one.count('<div class="fig"') >= 3
