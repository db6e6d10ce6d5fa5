"""The H_M -> H_m reduction of Sec. 4 and the closed-clutch linear system of eqs. 42-45.

Conventions (docs/model.md): SI units; r = τ_i τ_diff is input speed / output
speed (> 1 forward, < 0 reverse, 0 neutral); ω_v = v / R_eff.  The paper
writes eqs. 35, 38 and 44 with τ = 1/r (a speed ratio < 1); here they are
rewritten with r:

    α̇_t   = ω_clutch / r − ω_v                                          (eq. 35)
    T_sma = k_i α_t + b_i (ω_clutch / r − ω_v),   T_load = T_sma / r     (eq. 35)
    k1 = k_lin // k_sma,  k2 = r² (k_p // K_clutch),  k_i = k1 // k2       (eqs. 37-38)
    J_clutch_eq = J_clutch + J_p                                         (eq. 32)
    J_v_eq = J_v + J_w + J_d + J_s τ_diff²                                (eq. 40)
    b_v_eq = b_w + B_d + B_s τ_diff²                                      (eq. 41, resolved)

With the clutch Close (ω_clutch = ω_e) and J_1 = J_e + J_clutch_eq, eqs. 29,
31, 34, 35 and 39 give the linear system x = (α_t, ω_e, ω_v),
u = (T_e − T_offset, T_slope + T_air + T_roll + T_brake), the second input a
signed load torque (drag, rolling resistance and brake carry the sign of ω_v):

         ⎡  0            1/r                         −1           ⎤
    A_i = ⎢ −k/(r J_1)   −(b_e + B_p + b/r²)/J_1      b/(r J_1)    ⎥
         ⎣  k/J_v_eq      b/(r J_v_eq)               −(b + b_v)/J_v_eq ⎦

    B_i = [[0, 0], [1/J_1, 0], [0, −1/J_v_eq]],   C = [[0, 1, 0], [0, 0, 1]].

The (2,2) entry is −(b_e + B_p + b_i/r²)/J_1: the paper's eq. 44 prints
−((b_e + B_p) − (τ τ_diff)² b_i)/J_1, with which the closed driveline would gain
energy (see :meth:`ReducedModel.energy_rate`); and eq. 45's 1/(J_e + J_clutch)
is 1/J_1 (J_clutch there is the equivalent inertia of eq. 32).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed.clutch import mu_d
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.params import (
    V_EPS_DEFAULT,
    build_params,
    clutch_cap,
    overall_ratios,
    springs_characteristic,
)
from drivesynth.models.reduced import layout as RL

__all__ = ["N_FIT", "T_ENGINE_LIN", "DampingFit", "GearModel", "ReducedModel",
           "a_matrix", "analytic", "clutch_spring_line", "friction_line", "mu_d_constant", "parallel", "stiffness"]

T_ENGINE_LIN = 110.0        # degC: temperature of the T_fric linearisation (Sec. 4.1)
N_FIT = 2001                # points of the uniform grids of the least-squares fits


def parallel(a: float, b: float) -> float:
    """The operator a // b = a b / (a + b) of eq. 37 (springs in series)."""
    return a * b / (a + b)


# ---------------------------------------------------------------------------
# The analytic pieces of the reduction
# ---------------------------------------------------------------------------


def friction_line(veh, t_engine: float = T_ENGINE_LIN, n: int = N_FIT):
    """Least-squares line b_e ω + T_offset through T_fric(ω, t_engine) over idle..max speed (eq. 29, Fig. 21).

    The table is sampled on a uniform grid of ``n`` speeds, so the fit is the
    continuous L2 fit over the interval.  Returns (b_e, T_offset, info) with
    the rms and largest deviation of the line from the table.
    """
    P = build_params(veh)
    w = np.linspace(veh.engine.idle_speed, veh.engine.max_speed, n)
    tf = np.array([t_fric(P, float(v), float(t_engine)) for v in w])
    M = np.column_stack([w, np.ones_like(w)])
    (b_e, t_off), *_ = np.linalg.lstsq(M, tf, rcond=None)
    dev = M @ np.array([b_e, t_off]) - tf
    i = int(np.argmax(np.abs(dev)))
    info = {"t_engine_C": float(t_engine), "omega_range": [float(w[0]), float(w[-1])],
            "rms_N_m": float(np.sqrt(np.mean(dev ** 2))), "max_abs_N_m": float(abs(dev[i])),
            "max_abs_at_omega": float(w[i])}
    return float(b_e), float(t_off), info


def clutch_spring_line(veh, n: int = N_FIT):
    """Least-squares line K_clutch α through the clutch-spring characteristic (Fig. 22).

    Range: from the first to the last breakpoint of the characteristic.  The
    outer two segments are the mechanical stops (Sec. 2.3: "a mechanical stop
    makes the coupling rigid"; 300 N m/deg in the default car against 0.5-35
    N m/deg for the springs); beyond them the springs no longer work, and
    including any of them would let the arbitrary extent of a rigid stop set
    the fit.  The line goes through the origin (the characteristic does,
    and the paper writes K_clutch α).  Returns (K_clutch, (α_lo, α_hi), info).
    """
    bp = np.asarray(veh.clutch_springs.breakpoints, float)
    a = np.linspace(bp[0], bp[-1], n)
    T = springs_characteristic(veh, a)
    K = float(a @ T / (a @ a))
    dev = K * a - T
    info = {"alpha_range": [float(bp[0]), float(bp[-1])],
            "rms_N_m": float(np.sqrt(np.mean(dev ** 2))), "max_abs_N_m": float(np.max(np.abs(dev)))}
    return K, (float(bp[0]), float(bp[-1])), info


def mu_d_constant(veh, n: int = N_FIT) -> float:
    """The constant kinetic friction coefficient of H_m (Sec. 4.2).

    The mean of μ_d(|Δω|) over slip speeds 0..idle speed: a launch from rest
    slips from about the idle speed down to zero, which is where the clutch
    of a drive spends its slip time.
    """
    P = build_params(veh)
    s = np.linspace(0.0, veh.engine.idle_speed, n)
    return float(np.mean([mu_d(P, float(v)) for v in s]))


def a_matrix(r: float, k: float, b: float, J1: float, Jv: float, b_e: float, B_p: float, b_v: float) -> np.ndarray:
    """A_i of eq. 44 as derived here (see the module docstring), x = (α_t, ω_e, ω_v)."""
    return np.array([
        [0.0, 1.0 / r, -1.0],
        [-k / (r * J1), -(b_e + B_p + b / r ** 2) / J1, b / (r * J1)],
        [k / Jv, b / (r * Jv), -(b + b_v) / Jv],
    ])


def stiffness(veh, r: float, K_clutch: float):
    """(k1, k2, k_i) of eq. 38 for overall ratio r (engine suspensions rigid)."""
    sa, ti, gb = veh.semi_axle, veh.tire, veh.gearbox
    k_sma = 4.0 * sa.k_l * sa.k_r / (sa.k_l + sa.k_r)      # eq. 13
    k1 = parallel(ti.k_lin, k_sma)
    k2 = r * r * parallel(gb.k_p, K_clutch)
    return k1, k2, parallel(k1, k2)


# ---------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------


@dataclass
class DampingFit:
    """How b_i was identified from H_M (see identify.py)."""

    method: str                  # "lsq" (time-response least squares) | "decay" | "given"
    residual: float              # relative rms residual of the fit (both outputs, each scaled by its rms)
    residual_omega_e: float      # ||Δω_e,H_m - Δω_e,H_M|| / ||Δω_e,H_M||
    residual_omega_v: float
    f_HM_hz: float               # damped frequency of H_M's shuffle (damped-sinusoid fit)
    zeta_HM: float               # damping ratio of H_M's shuffle
    f_n_HM_hz: float
    sine_fit_residual: float     # relative residual of the damped-sinusoid fit to H_M
    operating_point: dict = field(default_factory=dict)
    hm_events_after_step: list = field(default_factory=list)

    def as_dict(self):
        """The fit as a plain dict."""
        return dict(self.__dict__)


@dataclass
class GearModel:
    """H_m's driveline in one gear (eqs. 35, 38): stiffness k, damping b at the wheel side."""

    gear: int
    ratio: float                 # r = τ_i τ_diff
    k: float                     # k_i [N m/rad]
    b: float                     # b_i [N m s/rad]
    k1: float                    # k_lin // k_sma
    k2: float                    # r² (k_p // K_clutch)
    fit: DampingFit | None = None


@dataclass
class ReducedModel:
    """H_m for one vehicle: the parameters of Sec. 4 and, per gear, the linear system of eqs. 42-45."""

    vehicle: str
    vehicle_hash: str
    J_e: float
    J_clutch_eq: float           # eq. 32
    J_v_eq: float                # eq. 40
    b_v_eq: float                # eq. 41 (resolved)
    b_e: float                   # eq. 29
    T_offset: float              # eq. 29
    B_p: float                   # eq. 34
    K_clutch: float              # Fig. 22
    K_clutch_range: tuple
    k_p: float
    mu_s: float
    mu_d: float                  # constant μ̆_d (eq. 33)
    clutch_cap: float            # n_s (2π/3)(R_ext³ − R_int³) [N m / Pa]
    stick_band: float
    R_eff: float
    M_v: float
    g: float
    air_coef: float              # 0.5 ρ C_x A R_eff³
    T_roll: float                # c_roll M_v g R_eff
    v_eps: float                 # regularisation speed of the Coulomb terms [rad/s]
    gears: dict                  # gear -> GearModel (reverse -1 and the forward gears 1..N of the vehicle)
    fits: dict = field(default_factory=dict)   # friction / spring line diagnostics
    friction_model: str = "line"  # "line": eq. 29 (H_m); "table": H_M's T_fric table (diagnostic only)

    def with_table_friction(self) -> ReducedModel:
        """A diagnostic copy of H_m that uses H_M's T_fric table (at the input's t_engine) instead of the
        line of eq. 29, to separate the error of the friction linearisation from the rest of the reduction."""
        return dataclasses.replace(self, friction_model="table")

    # -- per gear ------------------------------------------------------------
    @property
    def forward_gears(self) -> tuple[int, ...]:
        """The forward gears 1..N of the vehicle (each with its closed-clutch system)."""
        return tuple(sorted(g for g in self.gears if g > 0))

    @property
    def J_1(self) -> float:
        """J_e + J_clutch_eq: engine side inertia with the clutch Close."""
        return self.J_e + self.J_clutch_eq

    def gear_model(self, gear: int) -> GearModel:
        """The :class:`GearModel` of ``gear`` (-1, 1..N); InputError for neutral or an unknown gear."""
        if gear not in self.gears:
            raise InputError(f"gear: {gear} has no closed-clutch linear system; fix: use one of "
                             f"{', '.join(str(g) for g in sorted(self.gears))} (0 is neutral)")
        return self.gears[gear]

    def A(self, gear: int) -> np.ndarray:
        """A_i of eq. 44 for ``gear`` (3 x 3, x = (α_t [rad], ω_e [rad/s], ω_v [rad/s]))."""
        gm = self.gear_model(gear)
        return self.a_with(gear, gm.b)

    def a_with(self, gear: int, b: float) -> np.ndarray:
        """A_i of gear ``gear`` with the damping b_i replaced by ``b`` (for the identification)."""
        gm = self.gear_model(gear)
        return a_matrix(gm.ratio, gm.k, b, self.J_1, self.J_v_eq, self.b_e, self.B_p, self.b_v_eq)

    def B(self, gear: int | None = None) -> np.ndarray:
        """B_i of eq. 45 (3 x 2, inputs T_e - T_offset and the road load [N m]); the same in every gear."""
        return np.array([[0.0, 0.0], [1.0 / self.J_1, 0.0], [0.0, -1.0 / self.J_v_eq]])

    @staticmethod
    def C() -> np.ndarray:
        """C of eq. 42: the measured ω_e and ω_v [rad/s]."""
        return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])

    def statespace(self, gear: int):
        """The closed-clutch system of gear ``gear`` as a ``control.StateSpace`` with named signals."""
        import control  # python-control, a heavy import: loaded on first use

        return control.ss(self.A(gear), self.B(gear), self.C(), np.zeros((2, 2)),
                          states=list(RL.SS_STATES), inputs=list(RL.SS_INPUTS),
                          outputs=list(RL.SS_OUTPUTS), name=f"H_m_gear_{gear}")

    def shuffle(self, gear: int, b: float | None = None) -> dict:
        """The shuffle mode (complex pair of A_i): f_n, damped f_d [Hz], ζ, and all eigenvalues."""
        lam = np.linalg.eigvals(self.A(gear) if b is None else self.a_with(gear, b))
        cplx = lam[np.abs(lam.imag) > 1e-9]
        if cplx.size:
            lc = cplx[np.argmax(cplx.imag)]
        else:  # overdamped: take the fastest real mode
            lc = lam[np.argmax(np.abs(lam))]
        wn = abs(lc)
        return {"f_n_hz": float(wn / (2 * math.pi)), "f_d_hz": float(abs(lc.imag) / (2 * math.pi)),
                "zeta": float(-lc.real / wn) if wn > 0 else float("nan"),
                "eigenvalues": [complex(v) for v in lam]}

    def energy(self, gear: int, x) -> float:
        """Stored energy of the closed driveline: ½ J_1 ω_e² + ½ J_v ω_v² + ½ k α_t²."""
        a, we, wv = x
        return 0.5 * (self.J_1 * we * we + self.J_v_eq * wv * wv + self.gears[gear].k * a * a)

    def energy_rate(self, gear: int, x) -> float:
        """d/dt of :meth:`energy` [W] along ẋ = A_i x (inputs zero):
        −(b_e+B_p) ω_e² − b (ω_e/r − ω_v)² − b_v ω_v²."""
        H = np.diag([self.gears[gear].k, self.J_1, self.J_v_eq])
        x = np.asarray(x, float)
        return float(x @ H @ (self.A(gear) @ x))

    # -- export --------------------------------------------------------------
    def to_dict(self) -> dict:
        """H_m as plain data (JSON-ready): parameters, per-gear matrices and shuffle modes, fits, units."""
        gears = []
        rev = None
        for g in sorted(self.gears, key=lambda v: (v < 0, v)):
            gm = self.gears[g]
            sh = self.shuffle(g)
            d = {"gear": g, "ratio": gm.ratio, "k": gm.k, "b": gm.b, "k1": gm.k1, "k2": gm.k2,
                 "A": self.A(g).tolist(), "B": self.B(g).tolist(), "C": self.C().tolist(),
                 "f_n_hz": sh["f_n_hz"], "f_d_hz": sh["f_d_hz"], "zeta": sh["zeta"],
                 "eigenvalues": [[v.real, v.imag] for v in sh["eigenvalues"]],
                 "b_fit": gm.fit.as_dict() if gm.fit is not None else None}
            if g < 0:
                rev = d
            else:
                gears.append(d)
        return {
            "model": "H_m", "vehicle": self.vehicle, "vehicle_hash": self.vehicle_hash,
            "b_e": self.b_e, "T_offset": self.T_offset, "K_clutch": self.K_clutch,
            "K_clutch_range": list(self.K_clutch_range),
            "J_clutch_eq": self.J_clutch_eq, "J_v_eq": self.J_v_eq, "b_v_eq": self.b_v_eq,
            "J_e": self.J_e, "B_p": self.B_p, "mu_d": self.mu_d, "mu_s": self.mu_s,
            "t_engine_linearisation_C": T_ENGINE_LIN,
            "states": list(RL.SS_STATES), "inputs": list(RL.SS_INPUTS), "outputs": list(RL.SS_OUTPUTS),
            "units": {"k": "N m/rad", "b": "N m s/rad", "b_e": "N m s/rad", "T_offset": "N m",
                      "K_clutch": "N m/rad", "J": "kg m^2", "f_n_hz": "Hz"},
            "fits": self.fits, "gears": gears, "reverse": rev,
        }


# ---------------------------------------------------------------------------
# the parameters that follow by formula
# ---------------------------------------------------------------------------

def analytic(veh) -> ReducedModel:
    """Every parameter of H_m that follows from H_M by formula; b_i left at NaN."""
    e, c, gb, bo, ti, w = veh.engine, veh.clutch, veh.gearbox, veh.body, veh.tire, veh.wheel
    b_e, t_off, fr_info = friction_line(veh)
    K, rng, k_info = clutch_spring_line(veh)
    ratios = overall_ratios(veh)
    gears = {}
    for g in (-1, *veh.forward_gears):                 # reverse and every forward gear (eqs. 37-39 per gear)
        r = float(ratios[g + 1])
        k1, k2, k = stiffness(veh, r, K)
        gears[g] = GearModel(gear=g, ratio=r, k=k, b=float("nan"), k1=k1, k2=k2)
    return ReducedModel(
        vehicle=veh.meta.name, vehicle_hash=veh.spec_hash,
        J_e=e.J_e, J_clutch_eq=c.J_clutch + gb.J_p,                                 # eq. 32
        J_v_eq=bo.M_v * ti.R_eff ** 2 + w.J_w + gb.J_d + gb.J_s * gb.tau_diff ** 2,  # eq. 40
        b_v_eq=w.b_w + gb.B_d + gb.B_s * gb.tau_diff ** 2,                           # eq. 41 resolved
        b_e=b_e, T_offset=t_off, B_p=gb.B_p, K_clutch=K, K_clutch_range=rng, k_p=gb.k_p,
        mu_s=c.mu_s, mu_d=mu_d_constant(veh), clutch_cap=clutch_cap(veh), stick_band=c.stick_band,
        R_eff=ti.R_eff, M_v=bo.M_v, g=bo.g, air_coef=0.5 * bo.rho * bo.C_x * bo.A * ti.R_eff ** 3,
        T_roll=bo.c_roll * bo.M_v * bo.g * ti.R_eff, v_eps=V_EPS_DEFAULT, gears=gears,
        fits={"friction_line": fr_info, "clutch_spring_line": k_info},
    )
