"""Campaign and requirements specs: shipped files, expansion and seeds, one-line validation errors (exit 2)."""

from __future__ import annotations

import json

import pytest
from verify_helpers import SMALL, write

from drivesynth.base.errors import SpecError
from drivesynth.cli import main
from drivesynth.spec import campaign_path, load_campaign, load_requirements
from drivesynth.spec.project import defaults_root
from drivesynth.verify.cases import expand, sample_seed
from drivesynth.verify.verdicts import check_requirements

REQS = defaults_root() / "specs" / "requirements" / "default.toml"


def _one_line_exit2(capsys, argv, *needles):
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# --------------------------------------------------------------------------
# shipped campaigns
# --------------------------------------------------------------------------


def test_default_campaign_has_1416_cases_and_every_class():
    camp = load_campaign(campaign_path(None))
    cases = expand(camp)
    assert camp.name == "default"
    assert len(cases) == 1416, "the count is in the campaign's header, the README and docs/verification.md"
    classes = {c.scenario_class for c in cases}
    assert {"tip_in", "tip_out", "tip_out_tip_in", "launch", "upshift", "downshift", "slope_start",
            "brake"} <= classes
    assert {c.controller for c in cases} == {"open_loop", "damper", "lqr", "mpc", "shift", "launch", "shift_1_2",
                                             "shift_3_4", "shift_4_5", "shift_3_2", "launch_slope_6"}
    # every forward gear is verified with every controller on the pedal steps
    steps = {(c.gear, c.controller) for c in cases if c.scenario_class in ("tip_in", "tip_out", "tip_out_tip_in")}
    assert {(g, k) for g in range(1, 6) for k in ("open_loop", "damper", "lqr", "mpc")} <= steps
    ids = [c.case_id for c in cases]
    assert len(set(ids)) == len(ids)
    assert [c.index for c in cases] == list(range(len(cases)))


def test_ci_campaign_is_small_and_loads():
    cases = expand(load_campaign(campaign_path("ci")))
    assert 10 <= len(cases) <= 80


def test_seeds_per_plant_sample_shared_by_controllers(tmp_path):
    cases = expand(load_campaign(write(tmp_path, SMALL)))
    by_sample = {}
    for c in cases:
        by_sample.setdefault((c.sweep, c.sample), set()).add((c.seed, json.dumps(c.params, sort_keys=True)))
    assert all(len(v) == 1 for v in by_sample.values())   # same seed and draws for every controller
    seeds = [next(iter(v))[0] for v in by_sample.values()]
    assert len(set(seeds)) == len(seeds)
    c0 = cases[0]
    assert c0.seed == sample_seed(7, "mc", 0)
    # draws lie in their ranges; relative draws scale the nominal
    for c in cases:
        if c.sweep == "mc":
            assert 1100.0 <= c.params["body.M_v"] <= 1450.0
            assert 0.8 * 0.025 <= c.params["semi_axle.alpha_backlash"] <= 1.2 * 0.025
            assert 20.0 <= c.params["inputs.t_engine"] <= 110.0
        else:
            assert c.params["tire.k_lin"] in (pytest.approx(0.8 * 40e3), pytest.approx(1.2 * 40e3))


def test_expansion_is_reproducible_and_seed_dependent(tmp_path):
    p = write(tmp_path, SMALL)
    a, b = expand(load_campaign(p)), expand(load_campaign(p))
    assert a == b
    q = write(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "other.toml")
    c = expand(load_campaign(q))
    assert [x.seed for x in a] != [x.seed for x in c]
    assert [x.params for x in a] != [x.params for x in c]


def test_events_from_the_demand_tables():
    cases = {c.scenario: c for c in expand(load_campaign(campaign_path(None)))}
    assert cases["tip_in"].events == (1.0,)
    assert cases["tip_out_tip_in"].events == (1.0, 3.0)
    assert cases["tips_10s"].events == (1.0, 4.0, 7.0)
    assert cases["braking"].events == (1.0, 1.5, 3.2)     # tip-out, brake on, brake off


# --------------------------------------------------------------------------
# campaign validation: one line naming the key, exit 2 from the CLI
# --------------------------------------------------------------------------

BAD_CAMPAIGNS = [
    ('gain = 4.0 }', 'gain = 4.0, kp = 1 }', "controllers.damper.kp: unknown key"),
    ('gain = 4.0 }', 'gain = [4.0, 2.0] }', "controllers.damper.gain: lists 2 gains"),
    ('gain = 4.0 }', 'gain = [4.0, "a"] }', "controllers.damper.gain: must be a number or a list of numbers"),
    ('kind = "damper", gain = 4.0', 'kind = "lqr", gain = 4.0', "controllers.damper.kind: unknown controller kind"),
    ('damper = { kind = "damper", gain = 4.0 }', 'damper = "controllers/gains/nope.json"',
     "controllers.damper: gain file not found"),
    ('"body.M_v" = {', '"body.Mv" = {', 'sweep[0].random."body.Mv": unknown key'),
    ('"inputs.t_engine" = { uniform = [20.0, 110.0] }', '"inputs.T_e" = { uniform = [20.0, 110.0] }',
     'sweep[0].random."inputs.T_e": unknown case parameter'),
    ('uniform = [1100.0, 1450.0]', 'uniform = [-5.0, 1450.0]', "body.M_v: must be > 0"),
    ('uniform = [1100.0, 1450.0]', 'gauss = [1.0, 2.0]', 'sweep[0].random."body.M_v".gauss: unknown key'),
    ('points = [[2, 30.0], [3, 50.0]]', 'points = [[5, 20.0]]', "sweep[0].points[0]: gear 5 at 20.0 km/h"),
    ('scenarios = ["tip_in"]', 'scenarios = ["tipin"]', "sweep[0].scenarios[0]: is not a scenario"),
    ('controllers = ["damper"]', 'controllers = ["lqr"]', "sweep[1].controllers[0]: is not a controller"),
    ('class = "tip_in"', 'class = "tipin"', "scenarios.tip_in.class: must be"),
    ('file = "tip_in_2nd"', 'file = "nope"', "scenarios.tip_in.file: no such scenario"),
    ('seed = 7', 'seed = -1', "campaign.seed: must be >= 0"),
    ('[[sweep]]\nname = "grid"', '[[sweeps]]\nname = "grid"', "sweeps: unknown key"),
    ('"tire.k_lin" = { factor = [0.8, 1.2] }', '"tire.k_lin" = [1e6]', "tire.k_hyst: must be > k_lin"),
    ('"tire.k_lin" = { factor = [0.8, 1.2] }', '"clutch.mu_d" = [0.3]', 'sweep[1].grid."clutch.mu_d": is a list'),
    ('delay = 1', 'delay = -1', "sweep[1].sensors.delay: must be >= 0"),
    ('seed = 7', 'seed = 7\nrequirements = ["nope"]', "campaign.requirements[0]: no such requirements file"),
    ('draws = 2', 'draws = 0', "sweep[0].draws: must be >= 1"),
]


@pytest.mark.parametrize("old,new,needle", BAD_CAMPAIGNS, ids=[b[2].split(":")[0] for b in BAD_CAMPAIGNS])
def test_campaign_validation_error(tmp_path, capsys, old, new, needle):
    text = SMALL.replace(old, new, 1)
    assert text != SMALL, old
    p = write(tmp_path, text, "bad.toml")
    with pytest.raises(SpecError) as exc:
        load_campaign(p)
    msg = str(exc.value)
    assert "\n" not in msg and needle in msg and str(p) in msg and "fix:" in msg, msg
    _one_line_exit2(capsys, ["verify", str(p), "--out", str(tmp_path / "rep"), "--workers", "1"], needle)
    assert not (tmp_path / "rep" / "indices.csv").exists()


def test_gear_on_a_shift_scenario_is_rejected(tmp_path):
    text = SMALL.replace('[scenarios.tot]', '[scenarios.shift]\nfile = "shift_1_2"\nclass = "upshift"\n\n'
                         '[scenarios.tot]').replace('scenarios = ["tip_in"]', 'scenarios = ["tip_in", "shift"]')
    with pytest.raises(SpecError, match=r"sweep\[0\]\.points\[0\]: sets the gear, but scenario shift changes gear"):
        load_campaign(write(tmp_path, text))


def test_gain_file_validation(tmp_path):
    base = SMALL.replace('damper = { kind = "damper", gain = 4.0 }', 'damper = "gains.json"')
    p = write(tmp_path, base)
    (tmp_path / "gains.json").write_text("{not json")
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file .* is not readable JSON"):
        load_campaign(p)
    (tmp_path / "gains.json").write_text(json.dumps({"A": [], "B": [], "C": []}))
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file .* lacks D, dt"):
        load_campaign(p)
    good = {"A": [], "B": [], "C": [], "D": [[-4.0, 29.8, 1.0]], "dt": 0.02}
    (tmp_path / "gains.json").write_text(json.dumps(good))
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file dt = 0.02 s differs from scenario"):
        load_campaign(p)
    good["dt"] = 0.01
    good["D"] = [[1.0, 2.0]]
    (tmp_path / "gains.json").write_text(json.dumps(good))
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file .* inconsistent matrices"):
        load_campaign(p)
    # a design's gain file (drivesynth.synth.gains): format and vehicle are checked before anything runs
    design = {"format": "drivesynth-gains/1", "kind": "lqr", "name": "lqr", "settings": {}, "dt": 0.01,
              "vehicle": {"name": "default", "spec_hash": "0" * 64}}
    (tmp_path / "gains.json").write_text(json.dumps(design))
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file .* was designed for another vehicle"):
        load_campaign(p)
    design["format"] = "drivesynth-gains/0"
    (tmp_path / "gains.json").write_text(json.dumps(design))
    with pytest.raises(SpecError, match=r"controllers\.damper: gain file .* unsupported format"):
        load_campaign(p)


def test_not_a_campaign(tmp_path, capsys):
    veh = defaults_root() / "specs" / "vehicles" / "default.toml"
    with pytest.raises(SpecError, match="campaign: missing key: this is a vehicle spec"):
        load_campaign(veh)
    _one_line_exit2(capsys, ["verify", "no_such_campaign"], "no such campaign file or campaign name")


def test_cli_argument_errors(tmp_path, capsys):
    small_campaign = write(tmp_path, SMALL)
    _one_line_exit2(capsys, ["verify", str(small_campaign), "--workers", "0"], "--workers 0")
    _one_line_exit2(capsys, ["verify", str(small_campaign), "--case", "nope.0000.x"], "--case nope.0000.x")
    _one_line_exit2(capsys, ["verify", str(small_campaign), "--trace", str(tmp_path / "t.csv")], "--trace")
    (tmp_path / "file").write_text("x")
    _one_line_exit2(capsys, ["verify", str(small_campaign), "--out", str(tmp_path / "file")], "--out")


# --------------------------------------------------------------------------
# requirements validation
# --------------------------------------------------------------------------

BAD_REQUIREMENTS = [
    ('index = "rise_time"', 'index = "rise_tme"', "requirement[6].index: unknown index", "did you mean rise_time"),
    ('max = 0.35', 'max = 0.35\nmin = 0.1', "requirement[6].max: needs exactly one of max and min", "both"),
    ('id = "rise_time"', 'id = "sim_ok"', "requirement[6].id: repeats an earlier requirement id", ""),
    ('nan = "pass"', 'nan = "skip"', "requirement[4].nan: must be 'fail' or 'pass'", ""),
    ('controllers = "closed_loop"', 'controllers = "closed"', "requirement[2].controllers: must be", ""),
    ('controllers = "closed_loop"', 'controllers = ["lqr"]', "requirement[2].controllers[0]: is not a controller",
     "damper"),
]


@pytest.mark.parametrize("old,new,needle,extra", BAD_REQUIREMENTS, ids=[b[2].split(":")[0] for b in BAD_REQUIREMENTS])
def test_requirements_validation_error(tmp_path, capsys, old, new, needle, extra):
    text = REQS.read_text()
    bad = text.replace(old, new, 1)
    assert bad != text
    rp = write(tmp_path, bad, "reqs.toml")
    with pytest.raises(SpecError) as exc:
        check_requirements(load_requirements(rp), ["open_loop", "damper"])
    msg = str(exc.value)
    assert "\n" not in msg and needle in msg and extra in msg, msg
    camp = write(tmp_path, SMALL.replace('seed = 7', f'seed = 7\nrequirements = ["{rp}"]'), "c.toml")
    _one_line_exit2(capsys, ["verify", str(camp), "--workers", "1", "--out", str(tmp_path / "r")], needle)


def test_shipped_requirements_name_known_indices():
    r = load_requirements(REQS)
    check_requirements(r, ["open_loop", "damper"])
    assert len(r.requirement) >= 8
    assert all(q.rationale for q in r.requirement)


def test_per_event_and_parameter_columns_are_valid_indices():
    from drivesynth.verify.verdicts import is_index_column

    assert is_index_column("e2.first_shuffle_pp")
    assert is_index_column("param.body.M_v")
    assert not is_index_column("e2.nope")
    assert not is_index_column("e0.vdv")


@pytest.mark.parametrize("path", sorted((defaults_root() / "verification" / "campaigns").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_every_shipped_campaign_loads(path):
    cases = expand(load_campaign(path))
    assert cases and len({c.case_id for c in cases}) == len(cases)


# --------------------------------------------------------------------------
# contradictory gain files: refused when the campaign loads, before any case runs
# --------------------------------------------------------------------------

PLAIN_4 = {"A": [[0.0] * 4 for _ in range(4)], "B": [[0.0] * 3 for _ in range(4)], "C": [[0.0] * 4],
           "D": [[-4.0, 29.8, 1.0]], "dt": 0.01}


def _verify_refuses(tmp_path, capsys, gains, *needles, lead="gains.json: "):
    """``drivesynth verify`` of SMALL with the damper replaced by ``gains``: exit 2, one line, no output folder."""
    camp = write(tmp_path, SMALL.replace('damper = { kind = "damper", gain = 4.0 }', 'damper = "gains.json"'))
    (tmp_path / "gains.json").write_text(gains if isinstance(gains, str) else json.dumps(gains))
    out = tmp_path / "out"
    line = _one_line_exit2(capsys, ["verify", str(camp), "--out", str(out), "--workers", "1"],
                           lead, "controllers.damper", "fix:", *needles)
    assert not out.exists()
    return line


def test_plain_gain_file_with_u_min_above_u_max_is_refused(tmp_path, capsys):
    _verify_refuses(tmp_path, capsys, dict(PLAIN_4, u_min=200, u_max=145),
                    "u_min 200 is not below u_max 145", "u_min < u_max")
    _verify_refuses(tmp_path, capsys, dict(PLAIN_4, u_min=-60.0, u_max="145"), 'u_max is "145", not a number')


def test_plain_gain_file_with_wrong_x0_is_refused(tmp_path, capsys):
    _verify_refuses(tmp_path, capsys, dict(PLAIN_4, x0=[0.0, 0.0, 0.0]),
                    "x0 has 3 entries, the controller has 4 states", "give x0 with 4 numbers")
    _verify_refuses(tmp_path, capsys, dict(PLAIN_4, x0=[[0.0, 1.0], [2.0, 3.0]]), "x0 is not a list of numbers")


def test_plain_gain_file_with_good_limits_and_x0_loads(tmp_path):
    camp = write(tmp_path, SMALL.replace('damper = { kind = "damper", gain = 4.0 }', 'damper = "gains.json"'))
    (tmp_path / "gains.json").write_text(json.dumps(dict(PLAIN_4, u_min=-60.0, u_max=145.0, x0=[0.0] * 4)))
    assert load_campaign(camp).gains["damper"]["x0"] == [0.0] * 4


def _lqr_design():
    return json.loads((defaults_root() / "controllers" / "gains" / "lqr_default.json").read_text())


def test_design_gain_file_with_a_nan_is_refused(tmp_path, capsys):
    g = _lqr_design()
    g["gears"]["2"]["controller"]["D"][0][1] = float("nan")
    line = _verify_refuses(tmp_path, capsys, g, "gear 2 D holds a non-finite number", "fix: re-run the design")
    assert "has shape" not in line
    g = _lqr_design()
    g["passthrough"]["B"][0][0] = float("inf")
    _verify_refuses(tmp_path, capsys, g, "passthrough.B holds a non-finite number")


def test_design_gain_file_with_a_wrong_shape_is_refused(tmp_path, capsys):
    g = _lqr_design()
    g["gears"]["3"]["controller"]["D"] = [row[:3] for row in g["gears"]["3"]["controller"]["D"]]
    _verify_refuses(tmp_path, capsys, g, "gear 3 D has shape [1, 3], expected [1, 4]", "re-run the design")


def test_design_gain_file_errors_name_the_file(tmp_path, capsys):
    g = _lqr_design()
    g["dt"] = 0
    _verify_refuses(tmp_path, capsys, g, "gains.json has dt = 0", lead="gains.json")


def test_a_campaign_too_large_is_refused_before_any_work(tmp_path, capsys):
    """A grid product of 10^9 cases is one line and exit 2 at once, not hours of silent expansion."""
    import drivesynth.verify.cases as C
    from drivesynth.verify.run import as_campaign

    factors = ", ".join(str(0.9 + 1e-4 * i) for i in range(1000))
    gaps = ", ".join(str(0.01 + 1e-5 * i) for i in range(1000))
    text = SMALL.replace('"tire.k_lin" = { factor = [0.8, 1.2] }',
                         f'"tire.k_lin" = {{ factor = [{factors}] }}\n"semi_axle.alpha_backlash" = [{gaps}]\n'
                         f'"body.M_v" = [{", ".join(str(1100.0 + 0.1 * i) for i in range(1000))}]')
    camp_file = write(tmp_path, text)
    out = tmp_path / "rep"
    rc = main(["verify", str(camp_file), "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "(sweep grid: 1,000,000,000 = " in err[0] and "--max-cases" in err[0]
    assert not out.exists()
    # the count is the expansion's own: every shipped campaign counts what it expands to
    for name in ("ci", "shift_clutch"):
        camp = as_campaign(name)
        assert sum(C.count_cases(camp).values()) == len(C.expand(camp))
    # the cap can be raised, and is checked for sense
    small = write(tmp_path, SMALL, "small.toml")
    assert main(["verify", str(small), "--out", str(tmp_path / "s"), "--max-cases", "3", "--no-report"]) == 2
    assert "more than the cap of 3" in capsys.readouterr().err
    assert main(["verify", str(small), "--out", str(tmp_path / "s"), "--max-cases", "0"]) == 2
    assert "--max-cases 0: must be >= 1" in capsys.readouterr().err
