"""Plausibility of a vehicle spec: values the model runs but a real car would hardly have.

Validation (:mod:`drivesynth.spec.vehicle`) rejects what the model cannot run; the checks here flag
what it can run but that is physically doubtful, most often a slip of unit or of a digit.  Each
:class:`SpecWarning` names the field, the number, the threshold and what to check; the command line
prints them on stderr, one line each::

    drivesynth: warning: <field>: <why>; check <what to check>

from ``drivesynth check`` and at the start of ``simulate`` and ``verify``.  A warning never changes
an exit status and never stops a run.

The checks, computed from the spec as the model computes the same quantities:

* the clutch's static capacity T_clutch^max = mu_s n_s (2 pi / 3)(R_ext^3 - R_int^3) P_max (eq. 3;
  a locked clutch breaks away above (1 + stick_band) times it) below the engine's peak full-load
  torque: a closed clutch slips at full load;
* the shuffle natural frequency of a gear outside :data:`SHUFFLE_HZ`: the undamped closed-clutch
  mode of H_m (eqs. 32, 37-40, 44), f_n = sqrt(k_i (1 / (r^2 J_1) + 1 / J_v_eq)) / (2 pi), with
  k_i = (k_lin // k_sma) // r^2 (k_p // K_clutch), r = tau_i tau_diff, J_1 = J_e + J_clutch + J_p,
  J_v_eq = M_v R_eff^2 + J_w + J_d + J_s tau_diff^2 and K_clutch the least-squares line through the
  clutch-spring characteristic between its outer breakpoints (Fig. 22, the continuous fit);
* a vehicle mass outside :data:`MASS_KG`;
* an idle speed above :data:`IDLE_FRACTION` of the maximum engine speed;
* a friction table that ends below the maximum engine speed (the model holds the friction at its
  last value beyond the table);
* a step between consecutive forward gears above :data:`GEAR_STEP_MAX` (an upshift that more than
  halves the engine speed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from drivesynth.spec.scenario import Scenario
from drivesynth.spec.vehicle import Vehicle

__all__ = [
    "GEAR_STEP_MAX",
    "IDLE_FRACTION",
    "MASS_KG",
    "SHUFFLE_HZ",
    "SpecWarning",
    "clutch_spring_rate",
    "plant_warnings",
    "plausibility_warnings",
    "shuffle_frequencies",
]

#: Hz: the band of driveline shuffle (first torsional mode) frequencies of road vehicles; passenger cars
#: shuffle at 2-10 Hz, from the lowest gear to the highest.
SHUFFLE_HZ = (1.0, 20.0)
#: kg: the masses of passenger cars and light vans.
MASS_KG = (500.0, 4000.0)
#: The largest idle speed as a fraction of the maximum engine speed (cars idle at 10-15 % of it).
IDLE_FRACTION = 0.3
#: The largest ratio tau_i / tau_(i+1) between consecutive forward gears (cars: 1.2-1.9).
GEAR_STEP_MAX = 2.0


@dataclass(frozen=True)
class SpecWarning:
    """One doubtful value: the field, why it is doubtful (with the number and the threshold), what to check."""

    field: str
    why: str
    check: str

    @property
    def line(self) -> str:
        """``warning: <field>: <why>; check <what to check>``, one line."""
        return " ".join(f"warning: {self.field}: {self.why}; check {self.check}".split())

    def __str__(self) -> str:
        return self.line


def clutch_spring_rate(vehicle: Vehicle) -> float:
    """K_clutch: the least-squares line K alpha through the clutch-spring characteristic (Fig. 22).

    The characteristic is the piecewise-linear T_springs(alpha) through (0, 0) with the 8 segment
    stiffnesses; the fit runs between the outer breakpoints (beyond them are the mechanical stops), as
    H_m's reduction fits it, here in closed form: K = int alpha T dalpha / int alpha^2 dalpha.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    float
        K_clutch in N m/rad.
    """
    bp = np.asarray(vehicle.clutch_springs.breakpoints, float)
    k = np.asarray(vehicle.clutch_springs.stiffness, float)
    nodes = np.unique(np.concatenate([bp, [0.0]]))
    slopes = k[np.searchsorted(bp, 0.5 * (nodes[:-1] + nodes[1:]))]   # segment s lies between bp[s-1] and bp[s]
    steps = slopes * np.diff(nodes)
    i0 = int(np.searchsorted(nodes, 0.0))
    T = np.concatenate([[0.0], np.cumsum(steps)])
    T -= T[i0]                                                         # T_springs(0) = 0
    keep = (nodes[:-1] >= bp[0]) & (nodes[1:] <= bp[-1])
    x0, x1, t0, m = nodes[:-1][keep], nodes[1:][keep], T[:-1][keep], slopes[keep]
    num = np.sum((t0 - m * x0) * (x1**2 - x0**2) / 2.0 + m * (x1**3 - x0**3) / 3.0)
    den = (bp[-1] ** 3 - bp[0] ** 3) / 3.0
    return float(num / den)


def shuffle_frequencies(vehicle: Vehicle) -> dict[int, tuple[float, str]]:
    """The undamped shuffle frequency of each gear and the spring that dominates it.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    dict
        Gear (-1, 1..N) -> (f_n in Hz, the field of the softest spring in that gear: the largest share
        of the driveline's series compliance).
    """
    sa, ti, gb, e, c, w, bo = (vehicle.semi_axle, vehicle.tire, vehicle.gearbox, vehicle.engine, vehicle.clutch,
                               vehicle.wheel, vehicle.body)
    k_sma = 4.0 * sa.k_l * sa.k_r / (sa.k_l + sa.k_r)                      # eq. 13
    K_clutch = clutch_spring_rate(vehicle)
    J_1 = e.J_e + c.J_clutch + gb.J_p                                       # eq. 32
    J_v = bo.M_v * ti.R_eff**2 + w.J_w + gb.J_d + gb.J_s * gb.tau_diff**2   # eq. 40
    out = {}
    for g in (-1, *vehicle.forward_gears):
        r = vehicle.gear_ratio(g) * gb.tau_diff
        compliance = {"tire.k_lin": 1.0 / ti.k_lin, "semi_axle.k_l": 1.0 / k_sma,           # eqs. 37-38
                      "gearbox.k_p": 1.0 / (r * r * gb.k_p), "clutch_springs.stiffness": 1.0 / (r * r * K_clutch)}
        k_i = 1.0 / sum(compliance.values())
        f_n = math.sqrt(k_i * (1.0 / (r * r * J_1) + 1.0 / J_v)) / (2.0 * math.pi)
        out[g] = (f_n, max(compliance, key=compliance.get))
    return out


def _clutch(vehicle: Vehicle) -> list[SpecWarning]:
    c, e = vehicle.clutch, vehicle.engine
    cap = c.capacity(c.P_max)
    breakaway = cap * (1.0 + c.stick_band)
    i = int(np.argmax(e.full_load_torque))
    peak = e.full_load_torque[i]
    if breakaway >= peak:
        return []
    return [SpecWarning(
        "clutch.P_max",
        f"the clutch's static capacity mu_s n_s (2 pi/3)(R_ext^3 - R_int^3) P_max = {cap:.4g} N m (eq. 3; a "
        f"locked clutch breaks away above (1 + stick_band) times it, {breakaway:.4g} N m) is below the engine's peak "
        f"full-load torque {peak:.4g} N m (engine.full_load_torque at {e.full_load_speed[i]:.4g} rad/s): "
        "a closed clutch slips under full load",
        "clutch.P_max, mu_s, n_s, R_ext and R_int (a dry clutch carries 1.2 to 1.5 times the peak torque)")]


def _gear_name(gear: int) -> str:
    """A gear as the driver names it: R, 1..N."""
    return "R" if gear < 0 else str(gear)


def _shuffle(vehicle: Vehicle) -> list[SpecWarning]:
    lo, hi = SHUFFLE_HZ
    freqs = shuffle_frequencies(vehicle)
    bad = {g: fs for g, fs in freqs.items() if not lo <= fs[0] <= hi}
    if not bad:
        return []
    worst = max(bad, key=lambda g: max(bad[g][0] / hi, lo / bad[g][0]))
    spring = bad[worst][1]
    gears = " and ".join(f"gear {_gear_name(g)} ({f:.3g} Hz)" for g, (f, _) in bad.items())
    shaft = "semi_axle.k_l and k_r" if spring == "semi_axle.k_l" else spring
    return [SpecWarning(
        spring,
        f"the driveline's shuffle natural frequency (H_m, eqs. 37-44) is outside {lo:g} to {hi:g} Hz in {gears}; "
        f"{shaft} is its softest spring in gear {_gear_name(worst)}",
        f"the unit and value of {shaft}, then the other stiffnesses (tire.k_lin, semi_axle.k_l and k_r, "
        "gearbox.k_p, clutch_springs.stiffness) and the inertias (engine.J_e, body.M_v, wheel.J_w)")]


def _mass(vehicle: Vehicle) -> list[SpecWarning]:
    lo, hi = MASS_KG
    m = vehicle.body.M_v
    if lo <= m <= hi:
        return []
    return [SpecWarning("body.M_v", f"the vehicle mass {m:.6g} kg is outside {lo:g} to {hi:g} kg, the masses of "
                        "passenger cars and light vans", "the value and its unit (kg)")]


def _idle(vehicle: Vehicle) -> list[SpecWarning]:
    e = vehicle.engine
    frac = e.idle_speed / e.max_speed
    if frac <= IDLE_FRACTION:
        return []
    rpm = 30.0 / math.pi
    return [SpecWarning(
        "engine.idle_speed",
        f"idle_speed = {e.idle_speed:.6g} rad/s ({e.idle_speed * rpm:.0f} rpm) is {100 * frac:.0f} % of "
        f"max_speed = {e.max_speed:.6g} rad/s ({e.max_speed * rpm:.0f} rpm), above {100 * IDLE_FRACTION:.0f} %",
        "both values and their unit (rad/s = rpm x pi / 30)")]


def _friction_table(vehicle: Vehicle) -> list[SpecWarning]:
    e = vehicle.engine
    end = e.friction_speed[-1]
    if end >= e.max_speed:
        return []
    return [SpecWarning(
        "engine.friction_speed",
        f"the friction table ends at {end:.6g} rad/s, below max_speed = {e.max_speed:.6g} rad/s: above it the "
        f"model holds the friction at its last value ({', '.join(f'{row[-1]:.4g}' for row in e.friction_torque)} "
        "N m)",
        "engine.friction_speed and friction_torque: extend them up to max_speed")]


def _gear_steps(vehicle: Vehicle) -> list[SpecWarning]:
    r = vehicle.gearbox.ratios
    out = []
    for i in range(len(r) - 1):
        step = r[i] / r[i + 1]
        if step > GEAR_STEP_MAX:
            out.append(SpecWarning(
                f"gearbox.ratios[{i + 1}]",
                f"the step from gear {i + 1} to gear {i + 2} is {r[i]:.4g} / {r[i + 1]:.4g} = {step:.3g}, above "
                f"{GEAR_STEP_MAX:g}: the upshift more than halves the engine speed",
                "the ratios of both gears (input / output speed, gear 1 first)"))
    return out


_CHECKS = (_clutch, _shuffle, _mass, _idle, _friction_table, _gear_steps)


def plausibility_warnings(vehicle: Vehicle) -> list[SpecWarning]:
    """Every plausibility check of a vehicle spec (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        A validated vehicle spec (a scenario's plant overrides already applied, if any).

    Returns
    -------
    list of SpecWarning
        The doubtful values, in the order of the checks; empty for a plausible car.
    """
    return [w for check in _CHECKS for w in check(vehicle)]


def plant_warnings(vehicle: Vehicle, scenarios: Mapping[str, Scenario] | None = None) -> list[SpecWarning]:
    """The warnings of a vehicle and of the plants its scenarios make of it with their [plant] overrides.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle spec (a campaign's, or the one ``simulate`` is given).
    scenarios : mapping of str to Scenario, optional
        Scenarios by name; a scenario with overrides adds the warnings its plant has and the vehicle
        has not, each naming the scenario.

    Returns
    -------
    list of SpecWarning
        The vehicle's warnings, then the scenarios' new ones (each once).
    """
    out = plausibility_warnings(vehicle)
    seen = {w.line for w in out}
    for name, scen in (scenarios or {}).items():
        if not scen.plant.overrides:
            continue
        for w in plausibility_warnings(scen.apply_to(vehicle)):
            if w.line not in seen:
                seen.add(w.line)
                out.append(replace(w, why=f"{w.why} (with the plant.overrides of scenario {name})"))
    return out
