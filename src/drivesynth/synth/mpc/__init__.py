"""Anti-shuffle MPC on OSQP, gear-scheduled, designed on H_m.

    settings = load_settings()                      # controllers/settings/mpc.toml (validated)
    content = design(veh, settings)                 # the gain-file content (dict)
    ctrl = controller_from_gains(content)           # an MPCController for simulate()
    res = simulate(veh, scen, controller=ctrl)      # ctrl.n_fallbacks, ctrl.solve_status_counts

Formulation
-----------
Plant model per gear: H_m's closed-clutch system (eqs. 42-45, ``reduce(veh).A(g)``,
``B(g)``), x = (alpha_t, omega_e, omega_v), inputs T_e (the model adds -T_offset)
and the road-load torque d at the wheel, discretised with a zero-order hold at
``dt``.  Outputs of the cost, both referred to the engine side:

    shaft torque / r:  T_sma / r = (k alpha_t + b (omega_e / r - omega_v)) / r
    twist rate:        omega_e - r omega_v          (the shuffle, 0 for a rigid driveline)

Tracked quantity: the wheel (shaft) torque that the driver's demand T_d would give
on a rigid driveline at the current speeds (the quasi-static solution of H_m with
omega_e = r omega_v; :mod:`drivesynth.synth.common.reference`),

    T_ref = [J_v r (T_d - T_offset - c_e omega_e) + r^2 J_1 (b_v omega_v + d)] / (J_v + r^2 J_1),

c_e = b_e + B_p; so the MPC follows the demand without steady-state error
(T_e = T_d makes every tracking term zero at steady state) while the twist-rate
term damps the shuffle.  Cost, summed over k = 1..N (output terms) and over the N
inputs, everything in the scaled units of the settings' [scaling] table:

    w_T ((T_sma,k - T_ref) / (r s_T))^2 + w_s ((omega_e,k - r omega_v,k) / s_s)^2      (x w_N at k = N)
  + w_d ((T_e,k - T_d) / s_T)^2 + w_m ((T_e,k - T_e,k-1) / s_T)^2,  T_e,-1 = the applied torque.

w_s may be given per gear (``weights.twist_rate``, a list with one per forward gear 1..N of the vehicle,
checked against it at design): referred to the engine
side, one weight weighs a wheel-side twist rate with r^2, i.e. 14 / 26 times less in 4th / 5th than
in 1st on the default car.

QP (condensed): the decision is the scaled engine torque of the N steps,
U = T_e / s_T (the moves are the rows of a difference matrix, so the rate
limits are simple rows: the QP has N variables and 2N constraint rows); the
predictions are eliminated, the states scaled by the [scaling] table, so P
(N x N, dense, upper triangle) and A = [I; D] are fixed per gear and built once
(one OSQP object per gear, factorised once); each step only q = G theta (theta =
scaled estimated state, road load, demand, previous torque, 1) and the bounds
change (OSQP ``update(q=, l=, u=)``).  Solver settings ([osqp]): eps_abs =
eps_rel = 1e-5, warm start from the previous solution (OSQP keeps x and y;
``warm_start(x=shifted x)`` resets y and measured 2.5x the time), termination checked
every 3 iterations (most warm-started steps converge in 2-3), alpha = 1.0 (the
default over-relaxation 1.6 doubled the iterations of the unconstrained steps
on this QP), rho adapted at a fixed iteration interval (deterministic, not
time-based).  Measured first-move error against the exact QP solution over a
tip-in / tip-out run: below 0.01 N m (0.3 N m at eps 1e-4).

Constraints per step of the horizon:

* engine torque: T_min(omega_e) <= T_e,k <= T_full(omega_e), evaluated at the
  current measured engine speed (held over the horizon): T_full is the
  vehicle's full-load curve; T_min is the closed-throttle floor.  H_M's input
  T_e is the combustion torque and the model subtracts T_fric itself (eq. 2), so
  with the throttle closed T_e = 0 and the crankshaft's net torque is
  -T_fric(omega_e): ``lower_bound = "closed_throttle"`` is T_e >= 0, i.e. net
  torque >= -T_fric(omega_e).  ``lower_bound = "minus_friction"`` uses
  T_e >= -T_fric(omega_e, t_engine) instead, for a plant whose T_e input is the
  net engine torque.
* torque rate: |T_e,k - T_e,k-1| <= torque_rate_max dt, T_e,-1 the applied torque
  (clipped into the current bounds first, so the QP is always feasible).

Every solve's status is checked: anything but OSQP "solved" is counted
(``solve_status_counts`` by status, ``n_fallbacks``) and the command falls back to
the rate-limited demand, clip(T_d, T_prev - dT, T_prev + dT) within the bounds.
The command actually returned is always clipped into the bounds and the rate
window, and logged (``history()``) with the bounds, status, iterations and the
time of ``update + solve``.

Estimator: a steady-state Kalman filter (:mod:`drivesynth.synth.common.kalman`, scipy
``solve_discrete_are`` in the scaled units of [scaling]) on the discrete model augmented
with the road load d as a random walk, measurements
omega_e and omega_v, fed with the applied torque through ``update(u_applied)``
(current-estimator form: the QP starts from the corrected estimate x(k|k)).
Entering a gear initialises it from the measured speeds, the quasi-static twist
and the road load T_roll + c_air omega_v^2 of H_m.

Engine friction (``[friction]``): H_m's engine friction is the line b_e omega_e +
T_offset fitted to the vehicle's friction table at 110 degC (eq. 29), and a cold
engine has up to 65 % more (default car, 300 rad/s: 48.0 N m at 20 degC against
29.0).  With ``model = "table"`` the controller reads the oil temperature the ECU
measures (the reference ``t_engine``) and the model's engine torque is
T_e - dT, dT = T_fric(omega_e, t_engine) - (b_e omega_e + T_offset) with the gain
file's copy of the table (bilinear, clamped; ``friction_offset``), held over the
horizon: the QP solves for T_e - dT (demand, bounds and previous torque shifted
by dT, so its shaft-torque reference is the rigid driveline's under the friction
the engine has), the estimator is fed the applied torque minus dT and the
traverse law adds dT.  Without it the estimator took the difference for road load
(+33 % in a 20 degC cruise in 5th at 120 km/h) and in the backlash gap, where the
engine runs free, the traverse law under-fuelled by that much (coast-side impact
2.48 against 2.13 rad/s after a tip-out there).  ``model = "line"`` is H_m's own.

Gear scheduling and the clutch: one QP (one OSQP object) per gear of
``limits.gears``, built at construction from the gain file; any other gear
(neutral, reverse) passes the demand through, clipped to the engine-torque
bounds.  H_m is the closed-clutch model and the controller sees only the two
speeds: it acts only after |omega_e - r omega_v| <= ``slip_speed`` has held for
``engage_samples`` samples; while the clutch slips (launch, shift) the demand
passes through (an MPC on a slipping clutch's speeds drove the engine to full
load).  The estimator restarts on every take-over.  Once running, the MPC hands
back only above ``release_speed`` (hysteresis: after a backlash impact in 1st gear
r times the wheel-side twist rate reaches 10-15 rad/s at the engine; a slipping
clutch gives 50-200 rad/s).

The backlash (``[backlash]``, ``traverse = true``): H_m has none, so an estimator
on H_m alone reads the gap traverse as shaft twist (k times the gap: hundreds of
N m) and the MPC, believing the shaft already loaded, held the engine at its
friction torque with the driveline floating in the gap (0.2 s in a 1st-gear
tip-out: rise times 0.36-0.41 s over the campaign, against 0.35 s).  The estimator
therefore carries the FSM of eqs. 13-17 with the design vehicle's half gap
alpha_b: in contact (side +-1) its first state is H_m's twist alpha_t; a twist of
the other sign opens the gap, the first state becomes the position in the gap
(side alpha_b + alpha_t) and the prediction uses H_m with the shaft free (k = b = 0;
its filter is the 3-state one of omega_e, omega_v, load, since no measurement sees
the position); leaving [-alpha_b, alpha_b] is the contact on that side, the
overshoot the new twist.  In the gap no QP is solved: the traverse law sets the
engine torque that brings omega_e / r - omega_v to +-``traverse_speed`` (towards
the contact the demand's shaft torque asks for) with time constant
``traverse_time`` on the free engine side of H_m, in the bounds and the rate
window; at the contact the QP sees the relative speed as twist rate and brakes it.
Actuator delay (``horizon.delay`` = d samples, the ECU's torque path): the QP's
first move acts d samples late, so the QP starts from the estimate propagated
over the d commands still in the path (H_m in contact) and rate-limits against
the last of them.  It must match the ECU: on the default campaign's delay sweep
(d = 1, noisy sensors) the d = 0 design leaves tails at zeta 0.045 and the d = 1
design passes; the d = 1 design on an ECU without delay overshoots (first
peak-to-peak up to 0.72 of the step against 0.6).

The gap belongs to the vehicle, not to H_m: closed around H_m itself (``simulate(...,
model="Hm")``) the gap mode is a model mismatch by design (H_m's shaft is loaded
where the estimator sees a gap); ``traverse = false`` gives the MPC of H_m alone.

Timing: ``history()["solve_us"]`` is the wall time of update + solve.  The osqp
1.x Python wrapper's ``OSQP.update()`` and ``OSQP.solve()`` add about 35 us of
Python per step (np.maximum against OSQP_INFTY looked up per call, a
SimpleNamespace copy of every info field); with ``osqp.interface = "direct"``
the controller calls the wrapped solver object that those methods call (the
same C routines and status; bounds are finite so the clamp is not needed),
``"wrapper"`` uses the public API.

Modules: :mod:`~drivesynth.synth.mpc.layout` (names), :mod:`~drivesynth.synth.mpc.settings`,
:mod:`~drivesynth.synth.mpc.content` (``design`` and the gain-file content), :mod:`~drivesynth.synth.mpc.qp`
(the condensed QP of a gear and its OSQP solve), :mod:`~drivesynth.synth.mpc.controller` (the controller of a
gain file).
"""

from __future__ import annotations

from drivesynth.synth.mpc.content import design, design_summary, gear_content, kalman_gain, limits_block
from drivesynth.synth.mpc.controller import MPCController, controller_from_gains, interp1
from drivesynth.synth.mpc.layout import DEFAULT_OUT_REL, DEFAULT_SETTINGS_REL, GAP_STATUS, KIND, REF_NAMES
from drivesynth.synth.mpc.qp import OSQP_SOLVED, GearQP, condensed_prediction
from drivesynth.synth.mpc.settings import (
    Backlash,
    Estimator,
    Friction,
    Horizon,
    Limits,
    MPCSettings,
    OSQPSettings,
    Scaling,
    Weights,
    default_settings_path,
    load_settings,
    settings_from_dict,
)

__all__ = [
    "DEFAULT_OUT_REL",
    "DEFAULT_SETTINGS_REL",
    "GAP_STATUS",
    "KIND",
    "OSQP_SOLVED",
    "REF_NAMES",
    "Backlash",
    "Estimator",
    "Friction",
    "GearQP",
    "Horizon",
    "Limits",
    "MPCController",
    "MPCSettings",
    "OSQPSettings",
    "Scaling",
    "Weights",
    "condensed_prediction",
    "controller_from_gains",
    "default_settings_path",
    "design",
    "design_summary",
    "gear_content",
    "interp1",
    "kalman_gain",
    "limits_block",
    "load_settings",
    "settings_from_dict",
]
