"""The exponential path (method="exact") of H_M: its affine split against the flow, and its runs against
the reference path (scipy DOP853 at 1e-10) on every standard scenario, open and closed loop."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed import linear as LN
from drivesynth.models.detailed.hybrid import guard_values
from drivesynth.models.detailed.params import build_params
from drivesynth.models.detailed.rhs import rhs
from drivesynth.sim.controllers import speed_difference_damper
from drivesynth.sim.exact_cache import CONST, EXPM_PER_MODE, NP, NSUB, NZ, ModeCache, clear_caches
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.synth.registry import load_controller

REPO = Path(__file__).resolve().parents[2]
STANDARD = sorted(p.stem for p in (REPO / "specs" / "scenarios").glob("*.toml") if not p.stem.startswith("bench_"))
CLOSED_LOOP_SCENARIOS = ("tip_out_tip_in_2nd",)
FSMS = ("clutch", "gearbox", "backlash")


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module")
def P(veh):
    return build_params(veh)


def _modes():
    """Every clutch state x gear x backlash side x tire branch, with spring segments and suspension
    regimes cycling through their values."""
    for i, (cl, gear, bl, tb) in enumerate(itertools.product(range(3), range(-1, 6), range(3), range(5))):
        yield np.array([cl, i % 8, (i // 8) % 3, gear, bl, tb], dtype=np.int64)


def _state(rng, mode):
    x = np.zeros(L.NX)
    x[:L.NS] = rng.normal(size=L.NS) * [60, 60, 0.1, 60, 1e-3, 20, 1e-3, 1, 0.05, 20, 1e-3, 20]
    x[L.OMEGA_E] = abs(x[L.OMEGA_E]) + 80.0
    if mode[L.M_CLUTCH] == L.CLUTCH_CLOSE:
        x[L.OMEGA_CLUTCH] = x[L.OMEGA_E]
    return x


def _inputs(rng, gear):
    return np.array([rng.normal() * 50, 90.0, abs(rng.normal()) * 100, rng.normal() * 3, 1.5e5, gear])


def _jac(f, x, eps):
    """Central finite-difference Jacobian of f over the physical states."""
    J = np.zeros((f(x).size, L.NS))
    for j in range(L.NS):
        xp, xm = x.copy(), x.copy()
        xp[j] += eps[j]
        xm[j] -= eps[j]
        J[:, j] = (f(xp) - f(xm)) / (2 * eps[j])
    return J


def test_linear_part_is_the_jacobian_of_the_flow(P):
    """A_m equals the finite-difference Jacobian of rhs minus the slow channels' part, B ∂n/∂x, in every mode."""
    rng = np.random.default_rng(1)
    A = np.zeros((L.NS, L.NS))
    B = np.zeros((L.NS, LN.NCH))
    eps = np.array([1e-3, 1e-3, 1e-6, 1e-3, 1e-8, 1e-3, 1e-8, 1e-4, 1e-6, 1e-3, 1e-8, 1e-3])
    n_checked = 0
    for mode in _modes():
        mem = np.array([rng.choice([-1.0, 1.0]), rng.normal() * 0.01, rng.normal() * 50, 0.0])
        x = _state(rng, mode)
        u = _inputs(rng, mode[L.M_GEAR])
        dx = np.zeros(L.NX)

        def f(xx, mode=mode, mem=mem, u=u, dx=dx):
            rhs(xx, u, mode, mem, P, dx)
            return dx[:L.NS].copy()

        def ch(xx, mode=mode, mem=mem, u=u):
            n = np.zeros(LN.NCH)
            LN.channels(xx, u, mode, mem, P, n)
            return n

        LN.linear_part(P, mode, A, B)
        J = _jac(f, x, eps) - B @ _jac(ch, x, eps)
        scale = np.maximum(np.abs(A), 1.0)
        assert np.all(np.abs(J - A) <= 1e-5 * scale), mode
        # the split is exact at the point, not only in its derivative
        np.testing.assert_allclose(A @ x[:L.NS] + B @ ch(x), f(x), rtol=1e-12, atol=1e-9)
        n_checked += 1
    assert n_checked == 3 * 7 * 3 * 5


def test_dissipation_form_and_guards_match_the_model(P):
    """z^T Q z is rhs's W_diss rate; every guard is σ c_dir·x + d (hybrid.guard_values) in every mode."""
    rng = np.random.default_rng(2)
    Q = np.zeros((L.NS + LN.NCH, L.NS + LN.NCH))
    C = np.zeros((LN.NDIR, L.NS))
    n = np.zeros(LN.NCH)
    g = np.zeros(L.NG)
    dx = np.zeros(L.NX)
    active = 0
    for mode in _modes():
        mem = np.array([rng.choice([-1.0, 1.0]), rng.normal() * 0.01, rng.normal() * 50, 0.0])
        x = _state(rng, mode)
        u = _inputs(rng, mode[L.M_GEAR])
        rhs(x, u, mode, mem, P, dx)
        LN.channels(x, u, mode, mem, P, n)
        LN.dissipation_form(P, mode, Q)
        z = np.concatenate([x[:L.NS], n])
        assert z @ Q @ z == pytest.approx(dx[L.W_DISS], rel=1e-12, abs=1e-9)
        guard_values(x, u, mode, mem, P, g)
        LN.direction_rows(P, mode, C)
        for slot in range(L.NG):
            d, sg, off = LN.guard_affine(slot, u, mode, mem, n, P)
            if d < 0:
                assert g[slot] >= 1e299
                continue
            active += 1
            y = C[d] @ x[:L.NS]
            val = off - abs(y + LN.t4_offset(n, P)) if d == LN.DIR_T_LOCKED else sg * y + off
            assert val == pytest.approx(g[slot], rel=1e-12, abs=1e-12), (mode, slot)
    assert active > 500


def _augmented_system(P, mode):
    """Ã of the mode (ẋ = A x + B n, ṅ_slow = r, ṙ = 0) with the rows of ∫ω_e and ∫ω_v appended, the
    dissipation form Q on the same 28 states, and the guard directions C."""
    ns, nch = L.NS, LN.NCH
    A, B = np.zeros((ns, ns)), np.zeros((ns, nch))
    LN.linear_part(P, mode, A, B)
    At = np.zeros((NZ + 2, NZ + 2))
    At[:ns, :ns], At[:ns, ns:ns + nch] = A, B
    for k, ch in enumerate(LN.VARYING):
        At[ns + ch, ns + nch + k] = 1.0
    At[NZ, L.OMEGA_E] = At[NZ + 1, L.OMEGA_V] = 1.0
    Qxn = np.zeros((ns + nch, ns + nch))
    LN.dissipation_form(P, mode, Qxn)
    Q = np.zeros_like(At)
    Q[:ns + nch, :ns + nch] = Qxn
    C = np.zeros((LN.NDIR, ns))
    LN.direction_rows(P, mode, C)
    return At, Q, C, np.hstack([A, B])


@pytest.mark.parametrize("h", [1e-3, 5e-3])
def test_cached_propagators_are_the_exponentials_of_the_augmented_system(P, h):
    """Every mode's cached arrays equal scipy's expm of the augmented system taken directly: x(h), ∫ω_e and
    ∫ω_v over the step (ET, LI) from e^{hÃ}, the guard directions at each sub-point q h / NSUB (R) from
    e^{q h Ã / NSUB}, W_diss's form (M, MU) from Van Loan's block exponential at h, to 1e-10 of each array's
    size. At 5 ms the sub-step needs up to three halvings before its Padé approximant (at 1 ms none)."""
    ns, nch = L.NS, LN.NCH
    order = list(range(ns)) + [ns + c for c in LN.VARYING] + list(range(ns + nch, NZ)) + [ns + c for c in CONST]
    S = np.ones(NZ)
    S[ns + nch:] = 1.0 / h          # ζ holds Δn, the augmented state r = Δn / h

    def close(got, want):
        assert np.max(np.abs(got - want)) <= 1e-10 * np.max(np.abs(want)), (mode, np.max(np.abs(got - want)))

    cache = ModeCache(P, h)
    modes = list(_modes())
    for i, mode in enumerate(modes):
        cache.build(LN.mode_key(mode), mode)
        At, Q, C, AB = _augmented_system(P, mode)
        F = scipy.linalg.expm(h * At)
        close(cache.ET[i], (F[:ns, :NZ] * S)[:, order].T)
        close(cache.LI[i], (F[NZ:, :NZ] * S)[:, order])
        for q in range(1, NSUB):
            Fq = scipy.linalg.expm((q * h / NSUB) * At)
            close(cache.R[i, q - 1], (C @ (Fq[:ns, :NZ] * S))[:, order])
        V = scipy.linalg.expm(h * np.block([[-At.T, Q], [np.zeros_like(At), At]]))
        na = NZ + 2
        M = (V[na:, na:].T @ V[:na, na:])[:NZ, :NZ] * np.outer(S, S)
        M = (0.5 * (M + M.T))[np.ix_(order, order)]
        close(cache.M[i], M)
        np.testing.assert_array_equal(cache.M[i], cache.M[i].T)
        Mpp = cache.M[i, :NP, :NP]
        np.testing.assert_array_equal(cache.MU[i], 2.0 * np.triu(Mpp) - np.diag(np.diag(Mpp)))
        np.testing.assert_array_equal(cache.C[i], C)
        close(cache.CR[i], C @ AB)
    assert cache.built == int(cache.n[0]) == len(modes) == 3 * 7 * 3 * 5


def _controller(kind, veh):
    if kind == "open":
        return None
    if kind == "damper":
        return speed_difference_damper(veh, gear=None, gain=2.0)
    return load_controller(REPO / "controllers" / "gains" / "lqr_default.json", veh)


#: Every standard scenario in open loop (the reference runs are shared with the fast path's comparison), and
#: in closed loop the scenario that crosses the backlash twice under each controller law.
CASES = [(s, "open") for s in STANDARD] + [(s, k) for s in CLOSED_LOOP_SCENARIOS for k in ("damper", "lqr")]


@pytest.fixture(scope="module", params=CASES, ids=lambda p: f"{p[0]}-{p[1]}")
def trio(request, veh, reference_runs):
    """(exact, reference, fast) results of one scenario and controller; each reference run happens once."""
    name, kind = request.param
    scen = load_scenario(scenario_path(name))
    v = scen.apply_to(veh)
    ex = simulate(v, scen, controller=_controller(kind, veh), method="exact")
    if (name, kind) not in reference_runs:
        reference_runs[(name, kind)] = simulate(v, scen, controller=_controller(kind, veh), method="reference")
    fast = simulate(v, scen, controller=_controller(kind, veh))
    return ex, reference_runs[(name, kind)], fast


def _events(res):
    return [e for e in res.events_table() if e["fsm"] in FSMS]


def test_exact_finishes_cleanly_with_a_closed_energy_balance(trio):
    ex, ref, _ = trio
    assert ex.method == "exact"
    assert ex.counters["status"] == "ok"
    assert ex.counters["mode_repairs"] == 0
    assert ex.counters["chatter_samples"] == ref.counters["chatter_samples"] == 0
    np.testing.assert_array_equal(ex.t, ref.t)
    assert ex.energy.relative < 1e-6


def test_exact_events_agree_with_the_reference(trio):
    ex, ref, _ = trio
    ee, er = _events(ex), _events(ref)
    assert [(e["fsm"], e["from"], e["to"]) for e in ee] == [(e["fsm"], e["from"], e["to"]) for e in er]
    for a, b in zip(ee, er):
        assert a["time"] == pytest.approx(b["time"], abs=1e-4), (a, b)


def test_exact_backlash_contacts_agree_with_the_reference(trio):
    """Contact times within 0.02 ms, impact speeds within 0.5 % (the fast path's own tolerances)."""
    ex, ref, _ = trio
    ce, cr = ex.backlash_contacts(), ref.backlash_contacts()
    assert len(ce) == len(cr)
    for (te, se, ve), (tr, sr, vr) in zip(ce, cr):
        assert se == sr
        assert abs(te - tr) <= 2e-5
        if abs(vr) > 0.01:
            assert abs(ve - vr) <= 5e-3 * abs(vr)
        else:
            assert abs(ve - vr) <= 5e-5


def test_exact_traces_and_energy_terms_agree_with_the_reference(trio):
    ex, ref, _ = trio
    for name in ("omega_e", "omega_vehicle"):
        assert np.max(np.abs(ex[name] - ref[name])) <= 1e-3 * np.max(np.abs(ref[name])), name
    assert np.max(np.abs(ex["a_vehicle"] - ref["a_vehicle"])) <= 0.02 * np.ptp(ref["a_vehicle"])
    for fsm in FSMS:
        assert np.mean(ex[fsm] != ref[fsm]) < 0.01, fsm
    scale = max(abs(ref.energy.w_in), 1.0)
    for k in ("w_in", "d_kinetic", "w_diss", "w_slope", "w_reset"):
        assert getattr(ex.energy, k) == pytest.approx(getattr(ref.energy, k), abs=1e-4 * scale), k


def test_exact_steps_carry_the_run(trio):
    """Counts: most output steps are exact steps; the Dormand-Prince kernel takes the steps around
    transitions and the samples where the split does not hold (a Coulomb term in its linear zone at
    standstill, e.g. held on the brake), in all far fewer steps and evaluations than the fast path's."""
    ex, _, fast = trio
    c = ex.counters
    n_out = ex.t.size - 1
    assert c["exact_steps"] + c["guard_handovers"] + c["forcing_handovers"] <= n_out
    assert c["accepted_steps"] == c["exact_steps"] + c["dp5_steps"]
    assert c["exact_steps"] >= 0.5 * n_out
    assert c["dp5_steps"] < 0.75 * fast.counters["accepted_steps"]
    assert c["rhs_evaluations"] < 0.75 * fast.counters["rhs_evaluations"]
    assert c["modes_cached"] >= 1


def test_mode_cache_counts(veh):
    """A cold cache builds each visited mode once (EXPM_PER_MODE exponentials each); a second run of the same
    vehicle builds none, hits the same entries and gives the same result bit for bit."""
    scen = load_scenario(scenario_path("tip_out_tip_in_2nd"))
    v = scen.apply_to(veh)
    clear_caches()
    cold = simulate(v, scen, method="exact")
    warm = simulate(v, scen, method="exact")
    c0, c1 = cold.counters, warm.counters
    assert c0["mode_cache_misses"] == c0["modes_cached"] >= 2
    assert c0["matrix_exponentials"] == EXPM_PER_MODE * c0["mode_cache_misses"]
    assert c1["mode_cache_misses"] == c1["matrix_exponentials"] == 0
    assert c1["mode_cache_hits"] == c0["mode_cache_hits"] >= ex_samples(scen)
    np.testing.assert_array_equal(cold.x, warm.x)
    np.testing.assert_array_equal(cold.events, warm.events)
    # no standstill, no slip: the split holds everywhere, the kernel only takes the steps with a transition
    assert c1["forcing_handovers"] == 0
    assert c1["exact_steps"] + c1["guard_handovers"] == warm.t.size - 1
    assert c1["guard_handovers"] <= c1["events"]


def ex_samples(scen):
    return int(round(scen.scenario.duration / scen.scenario.dt))


class _PythonDamper:
    """The speed-difference damper through the generic protocol (the per-sample Python path)."""

    def __init__(self, lin):
        self.lin = lin
        self.dt = lin.dt
        self.u_min, self.u_max = lin.u_min, lin.u_max
        self.ref_names = lin.ref_names

    def reset(self):
        self.lin.reset()

    def output(self, t, y, ref, gear):
        return self.lin.output(t, y, ref, gear)

    def update(self, u):
        self.lin.update(u)


def test_python_controller_runs_the_same_law_on_the_exact_path(veh):
    scen = load_scenario(scenario_path("tip_out_tip_in_2nd"))
    a = simulate(veh, scen, controller=speed_difference_damper(veh, gear=None, gain=2.0), method="exact")
    b = simulate(veh, scen, controller=_PythonDamper(speed_difference_damper(veh, gear=None, gain=2.0)),
                 method="exact")
    assert a.counters["status"] == b.counters["status"] == "ok"
    np.testing.assert_allclose(b.u_command, a.u_command, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b["omega_e"], a["omega_e"], rtol=0, atol=1e-8)
    assert b.counters["exact_steps"] == a.counters["exact_steps"]


def test_simulate_offers_the_exact_path_on_the_detailed_model_only(capsys):
    from drivesynth.cli import main

    assert main(["simulate", "--scenario", "tip_in_2nd", "--method", "exact"]) == 0
    out = capsys.readouterr().out
    assert "energy balance" in out and "final speed" in out
    assert main(["simulate", "--method", "exact", "--model", "Hm"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--method exact: only for the detailed model" in err[0]
