"""Anti-shuffle LQR with a steady-state Kalman filter, per gear, on H_m.

Plant (H_m, clutch closed, gear g; docs/model.md "H_m"): x = (alpha_t, omega_e, omega_v),
inputs T_e - T_offset and the road-load torque T_load, measured y = (omega_e, omega_v)
(``ReducedModel.statespace(g)``).  r = tau_g tau_diff, k = k_g, b = b_g, J_1 = J_e + J_clutch_eq,
J_v = J_v_eq; the wheel (semi-axle) torque is T_sma = k alpha_t + b s with the twist rate
s = omega_e / r - omega_v.

**The driver's demand in the wheel-torque domain.**  The reference is the wheel torque a rigid,
shuffle-free driveline with the same inertias would carry under the demanded engine torque
(:mod:`drivesynth.synth.common.reference`, where H_m's exact twist dynamics are written out):

    T_ref = (J_v r n_dem + r^2 J_1 w) / (J_v + r^2 J_1),   n_dem = T_e_demand - T_offset - (b_e + B_p) omega_e,

w = b_v omega_v + T_load: the vehicle is to accelerate as the open-loop car would with the
demanded engine torque, without the shuffle.  (At constant speed T_ref = r n_dem, all of
the net demanded torque at the wheel.)

**LQR (design model).**  With T_e = T_e_demand + dT and eps = alpha_t - T_ref / k, the twist
dynamics are ds/dt = dT / (r J_1) - c (k eps + b s), eps' = s (T_ref held), a 2-state
oscillator that is H_m's shuffle: it is obtained from ``rm.statespace(g)`` by the change of
variables (alpha_t, omega_e, omega_v) -> (alpha_t, s, omega_v) after moving the friction
terms into n and w (:func:`shuffle_model`, which checks that the rigid-body speed decouples),
then discretised by zero-order hold at dt (:func:`drivesynth.synth.common.discrete.zoh`) and
augmented with the discrete integral of the tracking error e = T_ref - T_sma = -(k eps + b s):

    z = (eps, s, x_i),  z+ = A z + B dT,  A = [[Ad, 0], [-dt k, -dt b, 1]],  B = [Bd; 0].

Q = q_s s^2 + q_e e^2 + q_i x_i^2, R = 1 / torque_max^2 (Bryson's rule, settings [lqr]; each maximum one
value for every gear or a list with one per forward gear of the vehicle: the step the driver's demand
makes at the wheel, r times the engine's, shrinks with the gear, and so does the engine-side inertia that
crosses the backlash gap alone);
K = (R + B'PB)^-1 B'PA from the discrete Riccati equation (``control.dlqr``).

**Kalman filter.**  x_e = (alpha_t, omega_e, omega_v, T_load): H_m with its load input made a
random-walk state (so that the estimate is unbiased on slopes and with rolling resistance),
discretised by ZOH; process noise on the engine torque (sigma_engine_torque, held over the
sample) and on T_load (sigma_load_torque^2 dt per sample), measurement noise sigma_omega_e,
sigma_omega_v (settings [kalman]).  Steady-state gain from the DARE of the dual problem
(:mod:`drivesynth.synth.common.kalman`), used in the current-estimate form:

    x_f = x_p + M (y - C x_p),   x_p+ = Phi x_f + Gamma (u_applied - T_offset),   L = Phi M.

**One linear controller.**  The whole law (filter, reference, LQR, integrator, offsets) is
one gear-scheduled :class:`~drivesynth.sim.controllers.LinearController` (runs inside the
compiled loop), inputs v = (omega_e, omega_v, T_e_demand, one), state
x_c = (x_p (4), x_u), where x_u = -K_i x_i is the integrator held as a torque [N m] so that
it keeps its meaning when K_i changes with the gear.  E feeds the applied (clipped, delayed)
torque to the filter, so saturation does not wind the estimate up; the integrator is
conditioned (Hanus): it integrates the error of the realisable demand
T_dem + anti_windup (u_applied - u_command) / D_dem, the demand that would have produced the
applied torque (linear in x_c, v and u_applied, so it fits the A, B, E form).

Gear changes: the estimate and the integrator are carried from gear to gear (bumpless:
the same physical state in every gear, the new gear's filter corrects alpha_t and omega_e
after the synchroniser); in neutral and reverse (and gears without a design) the demand is
passed through (D = [0, 0, 1, 0]), the filter follows the measured speeds with alpha_t = 0
(H_m's neutral) and holds the load estimate, and the integrator is reset to zero.  The
filter assumes a closed clutch: the law is meant for driving with the clutch engaged
(tip-in / tip-out), not for launches or shifts with the clutch open or slipping (the
compiled loop schedules on the gear only).

Start: x_c = 0 would start the filter at zero speeds.  :meth:`LqrController.initial_state`
gives the state consistent with the first measurement (H_m's quasi-static state: the
driveline accelerating as one body under the demand and H_m's flat-road load);
:func:`prime` sets ``x0`` to it for a scenario, ``reset(y0, ref0, gear)`` sets it from a
measurement.

Torque limits (settings [limits]): u_min "closed_throttle" is T_e = 0 (T_e is the combustion
torque; the models subtract T_fric, so a closed throttle brakes with the full friction),
u_max "full_load_curve" the vehicle's full-load curve at the measured engine speed (the
compiled loop interpolates it every sample; clamped at the table's ends), "full_load_min" the
smallest torque of the curve (deliverable at every speed), "full_load_max" its peak, or a number.

Modules: :mod:`~drivesynth.synth.lqr.layout` (names, states, gear slots),
:mod:`~drivesynth.synth.lqr.settings`, :mod:`~drivesynth.synth.lqr.model` (design models, LQR weights,
Kalman filter, closed loop), :mod:`~drivesynth.synth.lqr.law` (the compiled law's matrices),
:mod:`~drivesynth.synth.lqr.limits`, :mod:`~drivesynth.synth.lqr.content` (``design`` and the gain-file
content), :mod:`~drivesynth.synth.lqr.controller` (the controller of a gain file, ``prime``).
"""

from __future__ import annotations

from drivesynth.synth.lqr.content import design, design_summary, eigenvalue_list, gear_design, shuffle_of
from drivesynth.synth.lqr.controller import LqrController, controller_from_gains, initial_controller_state, prime
from drivesynth.synth.lqr.law import controller_matrices, passthrough_matrices
from drivesynth.synth.lqr.layout import (
    CONTROLLER_STATES,
    DESIGN_STATES,
    ESTIMATOR_STATES,
    GAINS_REL,
    INPUT_NAMES,
    KIND,
    REF_NAMES,
    SETTINGS_REL,
    controller_gears,
    gains_slots,
)
from drivesynth.synth.lqr.limits import full_load_curve, reserve_block, torque_limits
from drivesynth.synth.lqr.model import closed_loop_matrix, kalman_design, lqr_design_model, lqr_weights, shuffle_model
from drivesynth.synth.lqr.settings import (
    DesignSection,
    KalmanSection,
    LimitsSection,
    LqrSection,
    LqrSettings,
    coerce_settings,
    default_settings_path,
    load_settings,
    load_settings_lqr,
)

__all__ = [
    "CONTROLLER_STATES",
    "DESIGN_STATES",
    "ESTIMATOR_STATES",
    "GAINS_REL",
    "INPUT_NAMES",
    "KIND",
    "REF_NAMES",
    "SETTINGS_REL",
    "DesignSection",
    "KalmanSection",
    "LimitsSection",
    "LqrController",
    "LqrSection",
    "LqrSettings",
    "closed_loop_matrix",
    "coerce_settings",
    "controller_from_gains",
    "controller_matrices",
    "default_settings_path",
    "design",
    "design_summary",
    "eigenvalue_list",
    "full_load_curve",
    "gear_design",
    "initial_controller_state",
    "kalman_design",
    "load_settings",
    "load_settings_lqr",
    "lqr_design_model",
    "lqr_weights",
    "passthrough_matrices",
    "prime",
    "reserve_block",
    "shuffle_model",
    "shuffle_of",
    "torque_limits",
    "controller_gears",
    "gains_slots",
]
