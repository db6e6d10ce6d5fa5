"""Plausibility warnings: legal but physically doubtful vehicle specs get one warning line each, not an error.

The quantities are checked against the model's own computation of them (H_M's clutch capacity, H_m's
stiffness and inertias), and the warnings through the real command line.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from drivesynth.cli import main
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.params import build_params
from drivesynth.models.reduced.reduction import analytic
from drivesynth.spec import load_scenario, load_vehicle, scenario_path
from drivesynth.spec.plausibility import (
    GEAR_STEP_MAX,
    IDLE_FRACTION,
    MASS_KG,
    SHUFFLE_HZ,
    SpecWarning,
    clutch_spring_rate,
    plant_warnings,
    plausibility_warnings,
    shuffle_frequencies,
)

REPO = Path(__file__).resolve().parents[2]
VEHICLE = REPO / "specs" / "vehicles" / "default.toml"
DEFAULT = load_vehicle(VEHICLE)


def variant(**overrides) -> object:
    return DEFAULT.model_copy_with({k.replace("__", "."): v for k, v in overrides.items()})


def test_the_default_car_is_plausible():
    assert plausibility_warnings(DEFAULT) == []


def test_the_shuffle_frequencies_are_h_ms():
    rm = analytic(DEFAULT)
    assert clutch_spring_rate(DEFAULT) == pytest.approx(rm.K_clutch, rel=1e-3)   # the 2001-point fit vs the integral
    J_1 = rm.J_e + rm.J_clutch_eq
    f = shuffle_frequencies(DEFAULT)
    for g, gm in rm.gears.items():
        want = math.sqrt(gm.k * (1.0 / (gm.ratio**2 * J_1) + 1.0 / rm.J_v_eq)) / (2.0 * math.pi)
        assert f[g][0] == pytest.approx(want, rel=1e-3), g
    # the default car shuffles at 3 Hz in 1st and 8 Hz in 5th, higher in a higher gear
    assert [round(f[g][0], 1) for g in (1, 2, 3, 4, 5)] == [3.1, 4.7, 6.1, 7.2, 8.0]


def test_clutch_capacity_below_peak_torque():
    veh = variant(clutch__P_max=80000.0)
    P = build_params(veh)
    cap = P[L.MU_S] * P[L.CLUTCH_CAP] * 80000.0                # H_M's T_clutch^max (eq. 3)
    assert cap == pytest.approx(veh.clutch.capacity(80000.0))
    assert cap * (1 + veh.clutch.stick_band) < max(veh.engine.full_load_torque) == 145.0
    (w,) = plausibility_warnings(veh)
    assert w.field == "clutch.P_max"
    assert f"{cap:.4g} N m" in w.why and "145 N m" in w.why and "slips under full load" in w.why
    assert w.line.startswith("warning: clutch.P_max: ") and "; check clutch.P_max, mu_s" in w.line
    # a clutch that just carries the peak torque passes: the threshold is the break-away torque
    p_ok = 145.0 / (veh.clutch.capacity(1.0) * (1 + veh.clutch.stick_band)) * 1.001
    assert plausibility_warnings(variant(clutch__P_max=p_ok)) == []


def test_a_soft_half_shaft_puts_the_shuffle_below_the_band():
    veh = variant(semi_axle__k_l=60.0, semi_axle__k_r=60.0)
    f = shuffle_frequencies(veh)
    low = [g for g in f if f[g][0] < SHUFFLE_HZ[0]]
    assert low and all(f[g][1] == "semi_axle.k_l" for g in low)
    (w,) = plausibility_warnings(veh)
    assert w.field == "semi_axle.k_l"
    assert "outside 1 to 20 Hz" in w.why and f"({f[1][0]:.3g} Hz)" in w.why
    assert "semi_axle.k_l and k_r is its softest spring" in w.why


def test_a_stiff_light_driveline_puts_the_shuffle_above_the_band():
    veh = variant(body__M_v=600.0, tire__k_lin=4e6, tire__k_hyst=1.2e7, semi_axle__k_l=6e5, semi_axle__k_r=6e5,
                  gearbox__k_p=1.5e6, engine__J_e=0.02)
    f = shuffle_frequencies(veh)
    assert max(x for x, _ in f.values()) > SHUFFLE_HZ[1]
    fields = [w.field for w in plausibility_warnings(veh)]
    assert fields == [f[5][1]], fields


@pytest.mark.parametrize("mass", [MASS_KG[0] - 1, MASS_KG[1] + 1, 11910.0])
def test_a_mass_outside_cars(mass):
    (w,) = [w for w in plausibility_warnings(variant(body__M_v=mass)) if w.field == "body.M_v"]
    assert f"{mass:.6g} kg" in w.why and "500 to 4000 kg" in w.why


def test_masses_at_the_bounds_pass():
    for m in MASS_KG:
        assert not [w for w in plausibility_warnings(variant(body__M_v=m)) if w.field == "body.M_v"]


def test_idle_above_the_fraction_of_max_speed():
    idle = 0.31 * DEFAULT.engine.max_speed
    (w,) = plausibility_warnings(variant(engine__idle_speed=idle))
    assert w.field == "engine.idle_speed" and "31 % of max_speed" in w.why and "above 30 %" in w.why
    assert plausibility_warnings(variant(engine__idle_speed=IDLE_FRACTION * DEFAULT.engine.max_speed)) == []


def test_friction_table_ending_below_max_speed():
    speeds = list(DEFAULT.engine.friction_speed)
    speeds[-1] = 600.0
    (w,) = plausibility_warnings(variant(engine__friction_speed=speeds))
    assert w.field == "engine.friction_speed"
    assert "ends at 600 rad/s, below max_speed = 628.3 rad/s" in w.why and "55.49" in w.why


def test_a_gear_step_above_the_limit():
    ratios = list(DEFAULT.gearbox.ratios)
    ratios[0] = ratios[1] * (GEAR_STEP_MAX + 0.5)
    (w,) = plausibility_warnings(variant(gearbox__ratios=ratios))
    assert w.field == "gearbox.ratios[1]" and "from gear 1 to gear 2" in w.why and "= 2.5, above 2" in w.why


def test_a_scenario_override_names_the_scenario(tmp_path):
    text = scenario_path("tip_in_2nd").read_text()
    p = tmp_path / "heavy.toml"
    p.write_text(text + '\n[plant]\noverrides = { "body.M_v" = 5000.0 }\n')
    scen = load_scenario(p)
    (w,) = plant_warnings(DEFAULT, {"heavy": scen})
    assert w.field == "body.M_v" and w.why.endswith("(with the plant.overrides of scenario heavy)")
    assert plant_warnings(DEFAULT, {"tip_in": load_scenario(scenario_path("tip_in_2nd"))}) == []


def test_a_warning_is_one_line():
    w = SpecWarning("a.b", "why\nmore", "what")
    assert w.line == "warning: a.b: why more; check what" == str(w)


# --------------------------------------------------------------------------
# the command line: check and simulate print the warnings, exit as without them, write nothing else
# --------------------------------------------------------------------------


def _doubtful_vehicle(tmp_path: Path) -> Path:
    text = VEHICLE.read_text()
    text, n = re.subn(r"(?m)^P_max = [0-9.]+", "P_max = 80000.0", text)
    assert n == 1
    text, n = re.subn(r"(?m)^M_v = [0-9.]+", "M_v = 4500.0", text)
    assert n == 1
    p = tmp_path / "doubtful.toml"
    p.write_text(text)
    return p


def test_check_prints_the_warnings_and_exits_0(tmp_path, capsys):
    p = _doubtful_vehicle(tmp_path)
    assert main(["check", str(p)]) == 0
    out, err = capsys.readouterr()
    assert out.startswith(f"{p}: ok (vehicle, sha256 ")
    lines = err.strip().splitlines()
    assert [ln.split(": ")[2] for ln in lines] == ["clutch.P_max", "body.M_v"], lines
    assert all(ln.startswith("drivesynth: warning: ") and "; check " in ln for ln in lines)
    assert "4500 kg is outside 500 to 4000 kg" in lines[1]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["doubtful.toml"]


def test_check_of_a_scenario_warns_about_its_plant(tmp_path, capsys):
    p = tmp_path / "heavy.toml"
    p.write_text(scenario_path("tip_in_2nd").read_text() + '\n[plant]\noverrides = { "body.M_v" = 5000.0 }\n')
    assert main(["check", str(p)]) == 0
    _, err = capsys.readouterr()
    assert err.startswith("drivesynth: warning: body.M_v: the vehicle mass 5000 kg") and "scenario tip_in_2nd" in err


def test_simulate_warns_first_and_runs(tmp_path, capsys):
    p = _doubtful_vehicle(tmp_path)
    out_csv = tmp_path / "x.csv"
    code = main(["simulate", "--vehicle", str(p), "--scenario", "tip_out_2nd", "--out", str(out_csv)])
    out, err = capsys.readouterr()
    assert code == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("drivesynth: warning: clutch.P_max: "), lines
    assert out_csv.is_file() and f"wrote {out_csv}" in out
