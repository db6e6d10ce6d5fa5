"""Trajectory optimisation on H_m with CasADi Opti: gear shifts and the launch.

Sec. 1.3 of the paper names the two gear-shift strategies of a robotised
gearbox and the launch:

* **shift without the clutch** (``variant = "no_clutch"``): bring the
  transmitted torque to zero, engage neutral, carry the engine speed to the
  new gear's speed (engine torque control; in neutral the engine, the closed
  clutch and the primary axle run free), engage, re-apply the torque;
* **shift with the clutch** (``variant = "clutch"``): torque to zero,
  decouple (open) the clutch, neutral, engage the new gear, couple the clutch
  (Slip with H_m's constant-μ̆_d torque, eq. 33) to lock-up, torque up;
* **launch** from standstill: clutch pressure and engine torque from Open
  through Slip to lock-up without stalling the engine, then torque up.

Each is a multi-phase optimal control problem on H_m (``drivesynth.models.reduced``),
one phase per discrete state of H_m it passes through, in a fixed sequence, solved
for minimum time under jerk, torque, speed and clutch-capacity limits.  One ipopt
solve; the phases that end in a commanded event (neutral, engagement, the end) then
wait, T_e and P_clutch held, for the next ECU sample, so that every lever / clutch
command falls on a sample (a wait is shorter than dt; the end states make it a hold).
The plan is played by a feedforward and a tracking law.

The modules, one concern each:

* ``settings``: the settings files (:class:`ShiftSettings`, :class:`LaunchSettings`);
* ``hm``: the numbers of H_m the NLP uses (:class:`HmNumbers`, shared with the simulator's);
* ``flow``: the phases and H_m's flow in each, RK4;
* ``nlp``: the multiple-shooting NLP (:class:`MultiPhaseProblem`; the constraints and phase ends);
* ``solve``: the optimisers (:class:`ShiftOptimizer`, :class:`LaunchOptimizer`), initial guesses;
* ``content``: the gain file of a plan (:func:`design_shift`, :func:`design_launch`, :func:`design_summary`);
* ``tracking``: the controller that plays it (:class:`TrajectoryController`; the tracking law);
* ``replay``: replays on H_m / H_M and their figures (:func:`replay_check`);
* ``timing``: cold and warm solve times (:func:`benchmark_times`).

Public API (the synthesis conventions of drivesynth.synth.registry)::

    load_shift_settings(path=None) -> ShiftSettings     design_shift(veh, settings) -> dict
    load_launch_settings(path=None) -> LaunchSettings   design_launch(veh, settings) -> dict
    controller_from_gains(data) -> TrajectoryController
    scenario_from_gains(data) -> Scenario               replay_check(veh, data, ...) -> dict
    ShiftOptimizer(veh, settings).solve(condition) (warm re-solves)
    benchmark_times(veh) -> {"trajopt_cold_s": ..., "trajopt_warm_s": ...}

``scenario_dict`` / ``scenario_from_gains`` / ``scenario_toml`` are drivesynth.spec.plan's, re-exported.
CasADi is imported with this package (the registry imports it on the first shift / launch design).
"""

from drivesynth.spec.plan import GAINS_FORMAT, scenario_dict, scenario_from_gains, scenario_toml
from drivesynth.synth.trajopt.content import _content as _content  # the tests build gain files from a Solution
from drivesynth.synth.trajopt.content import design_launch, design_shift, design_summary
from drivesynth.synth.trajopt.flow import MODES, WAIT_ENDS, Phase
from drivesynth.synth.trajopt.hm import HmNumbers, design_vehicle, hm_numbers, quasi_static_state
from drivesynth.synth.trajopt.nlp import MultiPhaseProblem
from drivesynth.synth.trajopt.replay import replay_check
from drivesynth.synth.trajopt.settings import (
    LaunchSettings,
    ShiftSettings,
    load_launch_settings,
    load_shift_settings,
    settings_with,
)
from drivesynth.synth.trajopt.solve import LaunchOptimizer, ShiftOptimizer, Solution
from drivesynth.synth.trajopt.timing import benchmark_times
from drivesynth.synth.trajopt.tracking import FeedforwardOnly, TrajectoryController, controller_from_gains

__all__ = [
    "GAINS_FORMAT", "MODES", "WAIT_ENDS", "FeedforwardOnly", "HmNumbers", "LaunchOptimizer", "LaunchSettings",
    "MultiPhaseProblem", "Phase", "ShiftOptimizer", "ShiftSettings", "Solution", "TrajectoryController",
    "benchmark_times", "controller_from_gains", "design_launch", "design_shift", "design_summary",
    "design_vehicle", "hm_numbers", "load_launch_settings", "load_shift_settings", "quasi_static_state",
    "replay_check", "scenario_dict", "scenario_from_gains", "scenario_toml", "settings_with",
]
