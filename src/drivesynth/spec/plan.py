"""A shift or launch plan's replay scenario: the conversion from a gain file's plan to a scenario.

A trajectory-optimised plan (``kind`` "shift" or "launch" in a ``drivesynth-gains/1`` file) carries
its own replay scenario (``schedule``: initial state, T_e feedforward, P_clutch and the gear lever per
sample, slope, engine temperature).  Campaigns (``plan = FILE``), the design scripts and the simulator's
CLI turn it into a :class:`~drivesynth.spec.scenario.Scenario` here, so that plain data stays in spec.
"""

from __future__ import annotations

from drivesynth.spec.common import toml_value
from drivesynth.spec.scenario import Scenario

__all__ = ["GAINS_FORMAT", "scenario_dict", "scenario_from_gains", "scenario_toml"]

#: The format tag of every gain file (written by drivesynth.synth.gains, checked by campaigns).
GAINS_FORMAT = "drivesynth-gains/1"


def scenario_dict(data: dict, name: str | None = None, description: str | None = None) -> dict:
    """The replay scenario of a plan as a TOML-shaped dict.

    T_e is the plan's feedforward (a controller from the gain file commands T_e instead); P_clutch and
    the gear lever are the plan's, all held per sample (``interp = "step"``); the output sample time is
    dt / 10.

    Parameters
    ----------
    data : dict
        The content of a shift or launch gain file (``kind``, ``name``, ``variant``, ``dt`` in s,
        ``plan`` with its phases, ``schedule`` with the initial state and the per-sample inputs:
        T_e in N m, P_clutch in Pa, the gear lever, slope in percent, T_brake in N m, t_engine in degC).
    name : str, optional
        The scenario name; default ``"trajopt_<gain-file name>"``.
    description : str, optional
        The scenario description; default: the plan's kind, name, variant and phases (times in s).

    Returns
    -------
    dict
        The [scenario], [initial] and [inputs] tables of a scenario spec.

    Raises
    ------
    KeyError, TypeError
        If ``data`` lacks a plan or a schedule.
    """
    sc = data["schedule"]
    kind = data["kind"]
    nm = name or f"trajopt_{data['name']}"
    if description is None:
        ph = ", ".join(f"{p['name']} {p['t0']:.2f}-{p['t1']:.2f} s" for p in data["plan"]["phases"])
        description = f"replay of the {kind} plan '{data['name']}' ({data['variant']}): {ph}"
    dt = float(data["dt"])
    te = sc["T_e"]
    return {
        "scenario": {"name": nm, "description": description, "duration": sc["duration"], "dt": dt,
                     "output_dt": dt / 10.0},
        "initial": dict(sc["initial"]),
        "inputs": {"T_e": {"t": list(te["t"]), "value": list(te["value"]), "interp": "step"},
                   "P_clutch": {"t": list(sc["P_clutch"]["t"]), "value": list(sc["P_clutch"]["value"]),
                                "interp": "step"},
                   "gear": {"t": list(sc["gear"]["t"]), "value": list(sc["gear"]["value"]), "interp": "step"},
                   "slope": sc["slope"], "T_brake": sc.get("T_brake", 0.0), "t_engine": sc["t_engine"]},
    }


def scenario_from_gains(data: dict, name: str | None = None) -> Scenario:
    """The replay scenario of a shift / launch gain file, validated.

    Parameters
    ----------
    data : dict
        The content of a shift or launch gain file (see :func:`scenario_dict`).
    name : str, optional
        The scenario name; default ``"trajopt_<gain-file name>"``.

    Returns
    -------
    Scenario
        The scenario of :func:`scenario_dict` (source ``<trajopt NAME>``).

    Raises
    ------
    SpecError
        If the schedule does not make a valid scenario.
    """
    return Scenario.from_dict(scenario_dict(data, name), source=f"<trajopt {data['name']}>")


def scenario_toml(data: dict, name: str | None = None) -> str:
    """The replay scenario as TOML text (for specs/scenarios/trajopt_*.toml).

    Loaded back with :func:`drivesynth.spec.load_scenario`, the text gives a scenario equal to
    :func:`scenario_from_gains` of the same data (floats are written with ``repr``, exact).

    Parameters
    ----------
    data : dict
        The content of a shift or launch gain file (see :func:`scenario_dict`), with plain Python values.
    name : str, optional
        The scenario name; default ``"trajopt_<gain-file name>"``.

    Returns
    -------
    str
        Two comment lines, then the [scenario], [initial] and [inputs] tables.
    """
    d = scenario_dict(data, name)

    val = toml_value

    lines = [f"# Generated from controllers/gains/{data['name']}.json by drivesynth.synth.trajopt.scenario_toml;",
             "# T_e is the plan's feedforward (a controller from the gain file commands T_e instead).", ""]
    for sec in ("scenario", "initial", "inputs"):
        lines.append(f"[{sec}]")
        for k, v in d[sec].items():
            lines.append(f"{k} = {val(v)}")
        lines.append("")
    return "\n".join(lines)
