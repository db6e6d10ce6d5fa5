"""Vehicle spec loading and validation (real TOML files, no mocks)."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest
from pydantic import ValidationError

from drivesynth.base.errors import InputError, SpecError
from drivesynth.spec import Scenario, Vehicle, default_vehicle_path, load_any, load_vehicle

DEFAULT = default_vehicle_path()
DEFAULT_TEXT = DEFAULT.read_text(encoding="utf-8")


def write(tmp_path: Path, text: str, name: str = "veh.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def edit(pattern: str, repl: str, text: str = DEFAULT_TEXT) -> str:
    """Replace the first line-anchored match of ``pattern``; fail if there is none."""
    new, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, f"pattern {pattern!r} not found in default.toml"
    return new


def spec_error(path: Path) -> str:
    with pytest.raises(SpecError) as exc:
        load_vehicle(path)
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{path}: "), msg
    assert "; fix: " in msg, msg
    return msg


# ---------------------------------------------------------------- default.toml


def test_default_path_is_in_repo() -> None:
    assert DEFAULT.is_file()
    assert DEFAULT.parts[-3:] == ("specs", "vehicles", "default.toml")


def test_default_loads_and_round_trips() -> None:
    veh = load_vehicle(DEFAULT)
    assert isinstance(veh, Vehicle)
    assert veh.source == str(DEFAULT)
    raw = tomllib.loads(DEFAULT_TEXT)
    dumped = veh.model_dump(mode="json")
    assert set(dumped) == set(raw)
    for table, values in raw.items():
        assert set(dumped[table]) == set(values), table
        for key, value in values.items():
            assert dumped[table][key] == value, f"{table}.{key}"
    # attribute access and types
    assert veh.engine.J_e == 0.15
    assert isinstance(veh.clutch_springs.breakpoints, tuple)
    assert all(isinstance(x, float) for x in veh.clutch_springs.breakpoints)
    assert isinstance(veh.clutch.n_s, int)
    assert isinstance(veh.body.M_v, float)  # written as 1191.0; ints would be accepted too


def test_default_numbers_follow_their_sources() -> None:
    veh = load_vehicle(DEFAULT)
    rpm = math.pi / 30
    e = veh.engine
    assert e.idle_speed == pytest.approx(701 * rpm, rel=1e-3)
    assert e.max_speed == pytest.approx(6000 * rpm, rel=1e-3)
    speeds_rpm = [0, 300, 700, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500, 6000]
    assert e.friction_speed == pytest.approx([n * rpm for n in speeds_rpm], rel=1e-3)
    hot = e.friction_torque[e.friction_temperature.index(110.0)]
    for n, torque in zip(speeds_rpm[1:], hot[1:]):
        x = n / 1000
        fmep = 0.97 + 0.15 * x + 0.05 * x * x
        assert torque == pytest.approx(fmep * 1e5 * 1.9e-3 / (4 * math.pi), rel=1e-3)
    assert hot[0] == 0.0
    for factor, row in zip([1.75, 1.35, 1.10, 1.00], e.friction_torque):
        assert row == pytest.approx([factor * h for h in hot], rel=1e-3)
    assert veh.clutch.capacity(veh.clutch.P_max) == pytest.approx(200.0, rel=1e-5)
    assert veh.clutch_springs.breakpoints == pytest.approx(
        [math.radians(d) for d in (-14, -9, -3, 0, 3, 10, 14)], rel=1e-3
    )
    assert veh.clutch_springs.stiffness == pytest.approx(
        [k * 180 / math.pi for k in (300, 20, 10, 0.5, 0.5, 15, 35, 300)], rel=1e-3
    )
    assert veh.suspension.alpha_1 == pytest.approx(math.radians(1.5), rel=1e-3)
    assert veh.gearbox.ratios == (3.25, 1.81, 1.21, 0.86, 0.64)
    assert 2 * veh.semi_axle.alpha_backlash == pytest.approx(0.05)


def test_every_default_value_has_a_source_label() -> None:
    for line in DEFAULT_TEXT.splitlines():
        s = line.strip()
        if re.match(r"^[A-Za-z_]\w*\s*=", s) and not s.startswith(("name", "description")):
            # the label is on the line, or (for multi-line lists / tables) on the line opening it
            assert re.search(r"#.*\b[SDE]\b", line) or s.endswith("["), line


def test_vehicle_is_frozen() -> None:
    veh = load_vehicle(DEFAULT)
    with pytest.raises(ValidationError):
        veh.engine.J_e = 1.0  # type: ignore[misc]


# ------------------------------------------------------------------ spec_hash


def test_spec_hash_stable_and_content_only(tmp_path: Path) -> None:
    a = load_vehicle(DEFAULT)
    b = load_vehicle(write(tmp_path, DEFAULT_TEXT, "copy.toml"))
    assert re.fullmatch(r"[0-9a-f]{64}", a.spec_hash)
    assert a.spec_hash == b.spec_hash  # source excluded
    assert a.source != b.source
    assert a == b and hash(a) == hash(b)  # equality is on content too
    # ints and floats of equal value validate to the same content
    c = load_vehicle(write(tmp_path, edit(r"^M_v = 1191.0", "M_v = 1191"), "int.toml"))
    assert c.spec_hash == a.spec_hash
    d = load_vehicle(write(tmp_path, edit(r"^M_v = 1191.0", "M_v = 1192.0"), "changed.toml"))
    assert d.spec_hash != a.spec_hash


# ------------------------------------------------------------ model_copy_with


def test_model_copy_with_replaces_and_revalidates() -> None:
    veh = load_vehicle(DEFAULT)
    new = veh.model_copy_with({"semi_axle.alpha_backlash": 0.03, "body.M_v": 1300})
    assert new.semi_axle.alpha_backlash == 0.03
    assert new.body.M_v == 1300.0 and isinstance(new.body.M_v, float)
    assert veh.semi_axle.alpha_backlash == 0.025  # original untouched
    assert new.spec_hash != veh.spec_hash
    assert new.engine == veh.engine
    assert veh.model_copy_with({}).spec_hash == veh.spec_hash
    assert veh.model_copy_with({"clutch.n_s": 3.0}).clutch.n_s == 3  # whole float -> int field

    with pytest.raises(SpecError, match=r"semi_axle\.alpha_backlash: must be >= 0"):
        veh.model_copy_with({"semi_axle.alpha_backlash": -0.01})
    with pytest.raises(SpecError, match=r"tire\.k_hyst: must be > k_lin"):
        veh.model_copy_with({"tire.k_lin": 200e3})
    with pytest.raises(SpecError, match=r"semi_axle\.alpha: unknown key"):
        veh.model_copy_with({"semi_axle.alpha": 0.03})
    with pytest.raises(SpecError, match=r"nosuch\.x: unknown key"):
        veh.model_copy_with({"nosuch.x": 1.0})
    with pytest.raises(SpecError, match=r"body: names a whole table"):
        veh.model_copy_with({"body": 1.0})


# ---------------------------------------------------------------- errors

CASES = [
    # (id, pattern, replacement, dotted key, phrase)
    ("unknown_top", r"^\[meta\]", "colour = 1\n[meta]", "colour", "unknown key"),
    ("unknown_nested", r"^J_e = 0.15", "J_ee = 0.15", "engine.J_ee", "unknown key"),
    ("missing_key", r"^J_e = 0.15.*$", "", "engine.J_e", "missing key"),
    ("missing_table", r"^\[body\][\s\S]*", "", "body", "missing key"),
    ("string_for_number", r"^J_e = 0.15", 'J_e = "0.15"', "engine.J_e", "must be a number"),
    ("bool_for_number", r"^J_e = 0.15", "J_e = true", "engine.J_e", "must be a number"),
    ("negative_inertia", r"^J_e = 0.15", "J_e = -0.15", "engine.J_e", "must be > 0"),
    ("negative_backlash", r"^alpha_backlash = 0.025", "alpha_backlash = -0.01",
     "semi_axle.alpha_backlash", "must be >= 0"),
    ("non_monotone_breakpoints", r"-0\.2443, -0\.1571", "-0.1571, -0.2443",
     "clutch_springs.breakpoints", "strictly increasing"),
    ("wrong_list_length", r"^damping = \[1\.0, ", "damping = [", "clutch_springs.damping", "exactly 8"),
    ("k_hyst_le_k_lin", r"^k_hyst = 120e3", "k_hyst = 40e3", "tire.k_hyst", "must be > k_lin"),
    ("mu_s_lt_mu_d0", r"^mu_s = 0.42", "mu_s = 0.30", "clutch.mu_s", "mu_d[0]"),
    ("nan", r"^J_e = 0.15", "J_e = nan", "engine.J_e", "finite"),
    ("inf", r"^k_p = 15e3", "k_p = inf", "gearbox.k_p", "finite"),
    ("float_for_int", r"^n_s = 2", "n_s = 2.0", "clutch.n_s", "must be an integer"),
    ("ratios_not_decreasing", r"^ratios = \[3\.25, 1\.81", "ratios = [1.81, 3.25",
     "gearbox.ratios", "strictly decreasing"),
    ("friction_first_not_zero", r"^    0\.0, 31\.42", "    1.0, 31.42", "engine.friction_speed", "first entry"),
    ("friction_row_length", r"26\.98, ", "", "engine.friction_torque[0]", "one entry per friction_speed"),
    ("friction_negative", r"26\.98, ", "-26.98, ", "engine.friction_torque[0][1]", "must be >= 0"),
    ("temperature_range", r"^friction_temperature = \[20\.0", "friction_temperature = [-50.0",
     "engine.friction_temperature[0]", "must be >= -40"),
    ("max_below_idle", r"^max_speed = 628\.3", "max_speed = 50.0", "engine.max_speed", "idle_speed"),
    ("r_int_ge_r_ext", r"^R_int = 0\.068", "R_int = 0.1", "clutch.R_int", "R_ext"),
    ("stick_band", r"^stick_band = 1e-3", "stick_band = 0.1", "clutch.stick_band", "must be < 0.1"),
    ("mu_d_length", r"^mu_d = \[0\.35, ", "mu_d = [", "clutch.mu_d", "same length"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_validation_errors(tmp_path: Path, case: tuple[str, str, str, str, str]) -> None:
    _, pattern, repl, key, phrase = case
    path = write(tmp_path, edit(pattern, repl))
    msg = spec_error(path)
    assert f": {key}: " in msg, msg
    assert phrase in msg, msg
    assert isinstance(SpecError(msg), InputError)


def test_table_given_as_number(tmp_path: Path) -> None:
    text = edit(r"^\[wheel\]\nJ_w = 1\.63.*\nb_w = 0\.2.*$", "")
    msg = spec_error(write(tmp_path, edit(r"^\[meta\]", "wheel = 3\n[meta]", text)))
    assert ": wheel: must be a table (got 3)" in msg, msg


def test_unknown_key_lists_allowed_keys(tmp_path: Path) -> None:
    msg = spec_error(write(tmp_path, edit(r"^k_l = 6e3", "k_left = 6e3")))
    assert "semi_axle.k_left: unknown key" in msg
    for allowed in ("k_l", "k_r", "b_sma", "alpha_backlash"):
        assert allowed in msg


def test_error_message_shape(tmp_path: Path) -> None:
    path = write(tmp_path, edit(r"^J_e = 0.15", "J_e = -0.15"))
    msg = spec_error(path)
    assert msg == (
        f"{path}: engine.J_e: must be > 0 (got -0.15); "
        "fix: give the crankshaft+flywheel inertia in kg m^2 as a positive number"
    )


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    msg = spec_error(path)
    assert "file not found" in msg


def test_toml_syntax_error_names_line(tmp_path: Path) -> None:
    text = edit(r"^J_e = 0.15", "J_e = = 0.15")
    line = text.splitlines().index(next(ln for ln in text.splitlines() if ln.startswith("J_e = =")))
    msg = spec_error(write(tmp_path, text))
    assert f"line {line + 1}" in msg
    assert "TOML syntax error" in msg


def test_load_any_dispatch(tmp_path: Path) -> None:
    assert isinstance(load_any(DEFAULT), Vehicle)
    path = write(tmp_path, '[foo]\nx = 1\n[bar]\ny = 2\n', "neither.toml")
    with pytest.raises(SpecError) as exc:
        load_any(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert "[engine]" in msg and "[scenario]" in msg and "[foo]" in msg
    # a scenario file given where a vehicle is expected
    sc = Path(DEFAULT).parents[1] / "scenarios" / "tip_in_2nd.toml"
    assert isinstance(load_any(sc), Scenario)
    with pytest.raises(SpecError, match="not a vehicle spec"):
        load_vehicle(sc)


def test_loading_writes_nothing(tmp_path: Path) -> None:
    path = write(tmp_path, DEFAULT_TEXT)
    before = sorted(p.name for p in tmp_path.iterdir())
    load_vehicle(path)
    load_any(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before
