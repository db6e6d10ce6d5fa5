"""The H_M -> H_m reduction (Sec. 4) and the closed-clutch linear system (eqs. 42-45).

Every expected value is computed here from the vehicle spec by hand formulas,
by an independent numerical linearisation of the H_m flow, or by an energy
argument; nothing is a stored output of the code under test.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.params import build_params, overall_ratios
from drivesynth.models.reduced import hybrid as RH
from drivesynth.models.reduced import layout as RL
from drivesynth.reduction.identify import fit_damped_sine, linear_step_response

GEARS = (1, 2, 3, 4, 5)


def hot_friction_row(veh):
    e = veh.engine
    j = list(e.friction_temperature).index(110.0)
    return np.asarray(e.friction_speed), np.asarray(e.friction_torque[j])


# ---------------------------------------------------------------------------
# eq. 29, Fig. 21-22, eqs. 32, 37-41
# ---------------------------------------------------------------------------


def test_friction_line_is_the_least_squares_line_of_the_hot_row(veh, rm):
    ws, tq = hot_friction_row(veh)
    w = np.linspace(veh.engine.idle_speed, veh.engine.max_speed, 5001)
    t = np.interp(w, ws, tq)                     # the table, interpolated independently
    b_e, t_off = np.polyfit(w, t, 1)
    assert rm.b_e == pytest.approx(b_e, rel=1e-3)
    assert rm.T_offset == pytest.approx(t_off, rel=1e-3)
    # least-squares normal equations: residual orthogonal to 1 and omega
    res = rm.b_e * w + rm.T_offset - t
    assert abs(res.mean()) < 1e-3 * t.mean()
    assert abs(np.mean(res * (w - w.mean()))) < 1e-3 * np.mean(t * w)


def test_clutch_spring_line_between_the_stops(veh, rm):
    cs = veh.clutch_springs
    bp = np.asarray(cs.breakpoints)
    k = np.asarray(cs.stiffness)
    # the characteristic by integrating the segment stiffnesses from (0, 0)
    a = np.linspace(bp[0], bp[-1], 20001)
    seg = np.searchsorted(bp, a)                 # segment index of each angle
    slope = k[np.clip(seg, 0, 7)]
    i0 = np.argmin(np.abs(a))
    da = np.diff(a)
    T = np.concatenate([[0.0], np.cumsum(0.5 * (slope[1:] + slope[:-1]) * da)])
    T -= T[i0]
    K = np.trapezoid(T * a, a) / np.trapezoid(a * a, a)
    assert rm.K_clutch == pytest.approx(K, rel=2e-3)
    assert rm.K_clutch_range == (pytest.approx(bp[0]), pytest.approx(bp[-1]))
    # the springs' working range excludes the stops: K lies between the softest and stiffest spring
    assert min(k[1:7]) < rm.K_clutch < max(k[1:7])


def test_rigid_body_inertia_and_damping_match_H_M(veh, rm):
    """Eqs. 32, 40, 41: merged inertias and viscous losses equal H_M's, seen at the wheel in every gear."""
    P = build_params(veh)
    gb = veh.gearbox
    for g in GEARS:
        r = overall_ratios(veh)[g + 1]
        j_HM = (P[L.J_E] + P[L.J_CLUTCH] + P[L.J_P]) * r ** 2 + P[L.J_HAT] + P[L.J_W] + P[L.J_V]
        assert rm.J_1 * r ** 2 + rm.J_v_eq == pytest.approx(j_HM, rel=1e-12)
        b_HM = P[L.B_P] * r ** 2 + P[L.B_HAT] + P[L.B_W]
        assert rm.B_p * r ** 2 + rm.b_v_eq == pytest.approx(b_HM, rel=1e-12)
    # eq. 41 resolved: a damping, not J_s / tau_diff^2 (an inertia)
    assert rm.b_v_eq == pytest.approx(veh.wheel.b_w + gb.B_d + gb.B_s * gb.tau_diff ** 2)
    assert rm.J_clutch_eq == pytest.approx(veh.clutch.J_clutch + gb.J_p)


def test_stiffness_is_the_series_compliance_at_the_wheel(veh, rm):
    """Eq. 38: 1/k_i = 1/k_lin + 1/k_sma + 1/(r² k_p) + 1/(r² K_clutch) (mounts rigid)."""
    sa = veh.semi_axle
    k_sma = 4 * sa.k_l * sa.k_r / (sa.k_l + sa.k_r)
    for g in GEARS + (-1,):
        r = overall_ratios(veh)[g + 1]
        c = 1 / veh.tire.k_lin + 1 / k_sma + 1 / (r * r * veh.gearbox.k_p) + 1 / (r * r * rm.K_clutch)
        assert rm.gears[g].k == pytest.approx(1 / c, rel=1e-12)
        assert rm.gears[g].ratio == pytest.approx(r)


# ---------------------------------------------------------------------------
# eqs. 42-45
# ---------------------------------------------------------------------------


def _close_flow(rm, gear, x3, te, tbrake=0.0):
    """H_m's hybrid flow (clutch Close, gear) at x3 = (α_t, ω_e = ω_c, ω_v), road loads that are not
    inputs of eq. 42 (drag, rolling) removed; returns (α̇_t, ω̇_e, ω̇_v)."""
    lin = dataclasses.replace(rm, air_coef=0.0, T_roll=0.0)
    P = RH.HmParams(lin)
    x = np.zeros(RL.NX)
    x[RL.ALPHA_T], x[RL.OMEGA_E], x[RL.OMEGA_C], x[RL.OMEGA_V] = x3[0], x3[1], x3[1], x3[2]
    mode = np.full(L.NM, RL.ABSENT, dtype=np.int64)
    mode[L.M_CLUTCH], mode[L.M_GEAR] = L.CLUTCH_CLOSE, gear
    mem = np.zeros(L.NMEM)
    u = np.zeros(L.NU)
    u[L.U_TE], u[L.U_TENG], u[L.U_TBRAKE], u[L.U_PCLUTCH], u[L.U_GEAR] = te, 110.0, tbrake, 2e5, gear
    dx = RH.rhs(x, u, mode, mem, P)
    assert dx[RL.OMEGA_E] == dx[RL.OMEGA_C]
    return np.array([dx[RL.ALPHA_T], dx[RL.OMEGA_E], dx[RL.OMEGA_V]])


@pytest.mark.parametrize("gear", GEARS + (-1,))
def test_A_B_equal_a_numerical_linearisation_of_the_flow(rm, gear):
    r = rm.gears[gear].ratio
    wv = 60.0 / abs(r) * np.sign(r)                # engine at 60 rad/s x sign: above the regularisation
    x0 = np.array([0.01, r * wv, wv])
    te0, tb0 = 50.0, 30.0
    J = np.empty((3, 3))
    for i in range(3):
        h = 1e-6 * max(1.0, abs(x0[i]))
        e = np.zeros(3)
        e[i] = h
        J[:, i] = (_close_flow(rm, gear, x0 + e, te0, tb0) - _close_flow(rm, gear, x0 - e, te0, tb0)) / (2 * h)
    np.testing.assert_allclose(rm.A(gear), J, rtol=1e-6, atol=1e-8 * np.abs(J).max())
    # input 2 is the signed road load: the brake opposes motion, so it enters as T_brake sign(ω_v)
    s = np.sign(wv)
    dB = np.column_stack([
        (_close_flow(rm, gear, x0, te0 + 1, tb0) - _close_flow(rm, gear, x0, te0 - 1, tb0)) / 2,
        s * (_close_flow(rm, gear, x0, te0, tb0 + 1) - _close_flow(rm, gear, x0, te0, tb0 - 1)) / 2,
    ])
    np.testing.assert_allclose(rm.B(gear), dB, rtol=1e-9, atol=1e-12)
    # and the flow is exactly affine: f(x) = A x + B (T_e - T_offset, T_brake sign(ω_v))
    f = _close_flow(rm, gear, x0, te0, tb0)
    np.testing.assert_allclose(f, rm.A(gear) @ x0 + rm.B(gear) @ [te0 - rm.T_offset, s * tb0],
                               rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("gear", GEARS + (-1,))
def test_closed_driveline_is_passive(rm, gear):
    """With inputs zero, d/dt (½ J_1 ω_e² + ½ J_v ω_v² + ½ k α_t²) = -(dissipation) <= 0 (eq. 44 resolved)."""
    gm = rm.gears[gear]
    r, k, b = gm.ratio, gm.k, gm.b
    Hm = np.diag([k, rm.J_1, rm.J_v_eq])
    A = rm.A(gear)
    S = Hm @ A + A.T @ Hm                          # dE/dt = ½ x' S x
    assert np.linalg.eigvalsh(0.5 * (S + S.T)).max() <= 1e-9 * np.abs(S).max()
    rng = np.random.default_rng(gear + 10)
    for x in rng.normal(size=(20, 3)) * [1e-2, 100.0, 10.0]:
        a, we, wv = x
        diss = (rm.b_e + rm.B_p) * we ** 2 + b * (we / r - wv) ** 2 + rm.b_v_eq * wv ** 2
        assert rm.energy_rate(gear, x) == pytest.approx(-diss, rel=1e-9)
    # the sign printed in eq. 44 would make the closed driveline gain energy
    Ap = A.copy()
    Ap[1, 1] = -(rm.b_e + rm.B_p - b / r ** 2) / rm.J_1
    x = np.array([0.0, 1.0, 0.0])
    if b / r ** 2 > rm.b_e + rm.B_p:
        assert x @ Hm @ (Ap @ x) > 0


@pytest.mark.parametrize("gear", GEARS)
def test_eigenfrequency_is_the_two_mass_frequency(rm, gear):
    gm = rm.gears[gear]
    j1 = rm.J_1 * gm.ratio ** 2
    wn2 = gm.k * (1 / j1 + 1 / rm.J_v_eq)
    undamped = dataclasses.replace(rm, b_e=0.0, B_p=0.0, b_v_eq=0.0)
    lam = np.linalg.eigvals(undamped.a_with(gear, 0.0))
    assert np.max(np.abs(lam.imag)) == pytest.approx(math.sqrt(wn2), rel=1e-9)
    assert np.min(np.abs(lam)) < 1e-9 * math.sqrt(wn2)          # the rigid-body mode
    sh = rm.shuffle(gear)
    # with the identified damping, f_n is the two-mass value to within the damping's small shift
    assert sh["f_n_hz"] == pytest.approx(math.sqrt(wn2) / (2 * math.pi), rel=0.02)
    assert sh["f_d_hz"] == pytest.approx(sh["f_n_hz"] * math.sqrt(1 - sh["zeta"] ** 2), rel=1e-6)


def test_shuffle_in_1_to_10_hz_rising_with_gear(rm):
    f = [rm.shuffle(g)["f_d_hz"] for g in GEARS]
    assert all(1.0 <= v <= 10.0 for v in f), f
    assert all(b > a for a, b in zip(f, f[1:])), f


@pytest.mark.parametrize("gear", (1, 3, 5))
def test_statespace_named_and_consistent(rm, gear):
    sys = rm.statespace(gear)
    assert isinstance(sys, control.StateSpace)
    assert sys.state_labels == ["alpha_t", "omega_e", "omega_v"]
    assert sys.output_labels == ["omega_e", "omega_v"]
    assert len(sys.input_labels) == 2
    np.testing.assert_array_equal(sys.A, rm.A(gear))
    wn, zeta, _ = control.damp(sys, doprint=False)
    i = np.argmax(wn)
    assert wn[i] / (2 * math.pi) == pytest.approx(rm.shuffle(gear)["f_n_hz"], rel=1e-9)
    assert zeta[i] == pytest.approx(rm.shuffle(gear)["zeta"], rel=1e-9)


@pytest.mark.parametrize("gear", (1, 4))
def test_steady_state_is_the_force_balance(rm, gear):
    """x_ss = -A⁻¹ B u: every inertia at one speed, the spring carrying the load (hand force balance)."""
    gm = rm.gears[gear]
    r = gm.ratio
    u1, u2 = 40.0, 150.0                     # T_e - T_offset [N m], road load [N m]
    xs = -np.linalg.solve(rm.A(gear), rm.B(gear) @ [u1, u2])
    wv = (r * u1 - u2) / (r * r * (rm.b_e + rm.B_p) + rm.b_v_eq)
    assert xs[2] == pytest.approx(wv, rel=1e-9)
    assert xs[1] == pytest.approx(r * wv, rel=1e-9)
    assert xs[0] * gm.k == pytest.approx(u2 + rm.b_v_eq * wv, rel=1e-9)
    dc = control.dcgain(rm.statespace(gear))
    np.testing.assert_allclose(dc @ [u1, u2], xs[1:], rtol=1e-9)


def test_damped_sine_fit_recovers_the_eigenvalue(rm):
    """The frequency measurement applied to H_M is exact on H_m's own linear response."""
    t = np.arange(0, 2.0, 1e-3)
    for g in (1, 5):
        x = linear_step_response(rm.A(g), rm.B(g), t, np.array([5.0, 0.0]))
        tw = x[:, 1] / rm.gears[g].ratio - x[:, 2]
        s = fit_damped_sine(t, tw)
        sh = rm.shuffle(g)
        assert s["f_d_hz"] == pytest.approx(sh["f_d_hz"], rel=1e-4)
        assert s["zeta"] == pytest.approx(sh["zeta"], rel=1e-3)


def test_linear_step_response_against_python_control(rm):
    t = np.linspace(0, 1.5, 1501)
    x = linear_step_response(rm.A(2), rm.B(2), t, np.array([5.0, 0.0]))
    sys = control.ss(rm.A(2), rm.B(2), np.eye(3), np.zeros((3, 2)))
    resp = control.forced_response(sys, t, np.vstack([np.full_like(t, 5.0), np.zeros_like(t)]))
    np.testing.assert_allclose(x.T, resp.outputs, rtol=1e-5, atol=1e-7 * np.abs(resp.outputs).max())


def test_reduce_rejects_bad_input(veh):
    from drivesynth.base.errors import InputError
    from drivesynth.reduction import reduce

    with pytest.raises(InputError, match="b_method"):
        reduce(veh, b_method="guess")
    with pytest.raises(InputError, match="gear 7"):
        reduce(veh, b={7: 1.0})
    with pytest.raises(InputError, match="damping"):
        reduce(veh, b=-1.0)
    rm2 = reduce(veh, b=20.0)
    assert all(gm.b == 20.0 and gm.fit.method == "given" for gm in rm2.gears.values())
