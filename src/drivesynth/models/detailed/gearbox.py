"""Sequential gearbox (paper Sec. 2.5, eqs. 10-12, Fig. 13).

With gear i engaged and r = τ_i τ_diff (input speed / output speed, > 1 for
the forward gears, < 0 in reverse):

    dα_p/dt = ω_p - r (ω_diff - ω_b)
    T_p     = k_p α_p + B_ps (ω_p - r (ω_diff - ω_b))      (primary-axle torque)
    J_p dω_p/dt = T_springs - B_p ω_p - T_p
    Ĵ dω_diff/dt = r T_p - B̂ ω_diff - T_sma                                   (eq. 10)
    Ĵ = J_s τ_diff² + J_d,  B̂ = B_s τ_diff² + B_d                             (eq. 11)

Neutral: T_p = 0 and α_p is held at 0 (eq. 12's "dα_p/dt = -1" is read as "not
a state"); primary and secondary sides are decoupled.

Deviations (docs/model.md): the paper writes 1/(τ_i τ_diff) on the right of
eq. 10 and J_s/τ_diff² in eq. 11, using τ for the speed ratio output/input,
while the first line of eq. 10 uses the inverse; one convention (ratios are
input/output speed, as in the spec) is used throughout, which is what the
energy balance requires.  No synchroniser is modelled by the paper; engaging
a gear applies an ideal synchroniser: a momentum-conserving impulsive reset
of ω_p, ω_diff and ω_b onto ω_p = r (ω_diff - ω_b), α_p = 0, the kinetic
energy lost being booked as dissipation.  Disengaging releases the elastic
energy of α_p the same way.

The FSM (Fig. 13) is sequential between the forward gears, 1 - 2 - ... - N (N the
vehicle's number of forward gears, ``gearbox.ratios``; the paper's car has five),
with neutral reachable from every gear and reverse only through neutral: N + 2 states.  A
lever request moves it one state per sample toward the request, so a request
that jumps gears passes through the states between (2 -> 4 passes 3, 3 -> R
passes N); N -> gear and gear -> N are one transition.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["ratio"]


@njit_leaf
def ratio(P, gear):
    """Overall ratio r = τ_i τ_diff (input speed / output speed) for gear -1, 0, 1..N (0 in neutral)."""
    return P[int(P[L.RATIO_OFF]) + gear + 1]
