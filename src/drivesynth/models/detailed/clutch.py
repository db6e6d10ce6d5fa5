"""Clutch plate (paper Sec. 2.2): FSM Open / Slip / Close (Fig. 8).

    T_clutch^max = μ_s n_s (2π/3) (R_ext³ - R_int³) P_clutch                   (eq. 3)
    Close: T_clutch = (T_e - T_fric) J_clutch/(J_clutch+J_e)
                      + T_springs J_e/(J_clutch+J_e)                           (eq. 4)
    Slip:  T_clutch = μ_d(ω_e - ω_clutch) n_s (2π/3)(R_ext³ - R_int³) P_clutch
                      sign(ω_e - ω_clutch)                                     (eq. 5)
    Open:  T_clutch = 0
    T_clutch - T_springs = J_clutch dω_clutch/dt                              (eq. 6)

Deviation (docs/model.md): eqs. 3 and 5 print an extra factor 1/3 after
(2π/3); the uniform-pressure friction torque of an annular face is
μ P (2π/3)(R_ext³ - R_int³), which is what is implemented.

Guards: Close -> Slip when |T_clutch(eq. 4)| > T_clutch^max (1 + band); Slip ->
Close when ω_e - ω_clutch crosses zero and |T_clutch(eq. 4)| <= T_clutch^max (1 + band),
otherwise the slip restarts in the direction of that torque (which then exceeds the
kinetic torque, since μ_s >= μ_d(0), so the slip grows and the guard cannot refire at
once).  The same threshold on both sides is what keeps the FSM from chattering at the
edge of the capacity; ``band`` (``clutch.stick_band``) lets a locked clutch carry up
to (1 + band) times its static capacity.  Lock-up merges the two inertias conserving
angular momentum.  P_clutch = 0 -> Open.

At a sample instant the pressure drives the FSM (:func:`clutch_at_sample`) and a clutch
frozen by chatter is released (:func:`unfreeze_at_sample`).  These decisions are H_m's
too (``drivesynth.models.reduced.hybrid.sample_update`` calls them from plain Python):
they take scalars only, the slip speed and the locked-clutch torque against the stick
threshold, which each model computes from its own state, and only when
:func:`locked_torque_needed` says a decision will read them (the torque law costs more
than the decisions, once per sample).
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.crankshaft import interp1
from drivesynth.models.detailed.wheel import sat

__all__ = ["SLIP_EPS", "STICK_SPEED", "clutch_at_sample", "locked_torque_needed", "mu_d", "sign_nz",
           "t_clutch_locked", "t_clutch_max", "t_clutch_slip", "unfreeze_at_sample"]

SLIP_EPS = 1e-3  # rad/s: regularisation of sign() while the clutch FSM is frozen by chatter
STICK_SPEED = 1e-6  # rad/s: slip speed below which a clutch released from a freeze may lock up at a sample


@njit_leaf
def mu_d(P, slip_speed):
    """Kinetic friction coefficient μ_d(|ω_e - ω_clutch|) (Fig. 9 table); ``slip_speed`` [rad/s]."""
    n = int(P[L.MU_N])
    off = int(P[L.MU_OFF])
    return interp1(P, off, off + n, n, abs(slip_speed))


@njit_leaf
def t_clutch_max(P, p_clutch):
    """Static torque capacity T_clutch^max [N m] (eq. 3) at the pressure ``p_clutch`` [Pa]."""
    return P[L.MU_S] * P[L.CLUTCH_CAP] * p_clutch


@njit_leaf
def t_clutch_slip(P, p_clutch, slip_speed, slip_sign):
    """Slipping clutch torque [N m] (eq. 5) at ``p_clutch`` [Pa], ``slip_speed`` [rad/s]; the sign is the
    FSM's slip direction ``slip_sign``.

    ``slip_sign == 0`` marks a clutch whose FSM was frozen after chatter (see
    hybrid.py): sign() is then regularised as sat(slip / SLIP_EPS), so the
    friction still opposes the actual slip until the next sample.
    """
    s = slip_sign
    if s == 0.0:
        s = sat(slip_speed, SLIP_EPS)
    return mu_d(P, slip_speed) * P[L.CLUTCH_CAP] * p_clutch * s


@njit_leaf
def t_clutch_locked(P, t_e, t_fr, t_springs):
    """Torque the locked clutch must carry [N m] (eq. 4) from T_e, T_fric and T_springs [N m]."""
    je = P[L.J_E]
    jc = P[L.J_CLUTCH]
    return ((t_e - t_fr) * jc + t_springs * je) / (jc + je)


@njit_leaf
def sign_nz(v):
    """sign(v) with sign(0) = +1 (a slip direction is never 0)."""
    return 1.0 if v >= 0.0 else -1.0


@njit_leaf
def locked_torque_needed(state, slip_sign, p_clutch, slip_speed):
    """Whether the clutch decisions of this sample instant read the locked-clutch torque and threshold.

    They do for a clutch frozen in Slip (``slip_sign`` 0) whose speeds agree (the lock-up test of
    :func:`unfreeze_at_sample`) and for an Open clutch under pressure at equal speeds (the stick
    test of :func:`clutch_at_sample`); otherwise the caller may pass any value for them.
    ``p_clutch`` [Pa], ``slip_speed`` = ω_e - ω_clutch [rad/s].
    """
    if state == L.CLUTCH_SLIP:
        return slip_sign == 0.0 and abs(slip_speed) < STICK_SPEED
    # the negations of the tests clutch_at_sample makes, so that a NaN pressure agrees with it
    return state == L.CLUTCH_OPEN and not (p_clutch <= 0.0) and not (slip_speed != 0.0)


@njit_leaf
def unfreeze_at_sample(slip_speed, t_locked, t_stick):
    """Release a clutch frozen in Slip by chatter, at the next sample instant.

    Parameters
    ----------
    slip_speed : float
        ω_e - ω_clutch [rad/s].
    t_locked : float
        The torque a locked clutch would carry (eq. 4 for H_M, eq. 31 for H_m) [N m].
    t_stick : float
        The stick threshold T_clutch^max (1 + band) [N m].

    Returns
    -------
    slip_sign : float
        The slip direction the FSM restarts with, ±1.
    lock : bool
        True when the speeds agree (below ``STICK_SPEED``) and the clutch sticks: the caller
        merges the inertias and enters Close.
    """
    return sign_nz(slip_speed), abs(slip_speed) < STICK_SPEED and abs(t_locked) <= t_stick


@njit_leaf
def clutch_at_sample(state, p_clutch, slip_speed, t_locked, t_stick):
    """The clutch state the pressure asks for at a sample instant (Fig. 8).

    P_clutch <= 0: Open.  P_clutch > 0 on an Open clutch: Slip in the direction of the slip
    speed; with the speeds equal, Close if the clutch sticks (|t_locked| <= t_stick), else Slip
    in the direction of ``t_locked``.  Any other state is kept.  No inertias merge here: an
    Open clutch closes only at equal speeds.

    Parameters
    ----------
    state : int
        The clutch state (``CLUTCH_OPEN``, ``CLUTCH_SLIP``, ``CLUTCH_CLOSE``).
    p_clutch : float
        Clutch pressure P_clutch [Pa].
    slip_speed : float
        ω_e - ω_clutch [rad/s].
    t_locked : float
        The torque a locked clutch would carry [N m].
    t_stick : float
        The stick threshold T_clutch^max (1 + band) [N m].

    Returns
    -------
    new_state : int
        The clutch state after the sample instant.
    slip_sign : float
        The slip direction ±1 when ``new_state`` is a new Slip, else 0.0 (unused).
    """
    if p_clutch <= 0.0:
        return L.CLUTCH_OPEN, 0.0
    if state == L.CLUTCH_OPEN:
        if slip_speed != 0.0:
            return L.CLUTCH_SLIP, sign_nz(slip_speed)
        if abs(t_locked) <= t_stick:
            return L.CLUTCH_CLOSE, 0.0
        return L.CLUTCH_SLIP, sign_nz(t_locked)
    return state, 0.0
