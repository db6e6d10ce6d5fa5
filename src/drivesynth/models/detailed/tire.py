"""Tire torsion with hysteresis (paper Sec. 2.7, eqs. 19-23, Figs. 15-17).

    dα_tire/dt = ω_w - ω_vehicle                                               (eq. 19)
    Start:        T̂_tire = k_hyst α_tire + b_t (ω_w - ω_vehicle)              (eq. 20)
    stiff branch: T̂_tire = k_hyst (α_tire - α_0) + T_0 + b_t (ω_w - ω_vehicle)
    soft branch:  T̂_tire = k_lin  (α_tire - α_0) + T_0 + b_t (ω_w - ω_vehicle)  (eqs. 21-22)
    T_tire = T̂_tire - T_roll                                                   (eq. 23)

FSM (Fig. 16), following the text: Start (stiff, virgin) -> One once
α_tire > α_l/2 (soft, loading up) or -> Three once α_tire < -α_l/2 (soft,
loading down).  One -> Two when the torsion reverses (ω_w - ω_vehicle
crosses zero downwards): stiff unloading over at most α_l; Two -> Three after
α_l, or back to One above its reversal point.  Three -> Four at the upward
reversal, Four -> One after α_l, or back to Three below its reversal point.
(α_0, T_0) is the point where the active branch started, set by continuity
at every switch.

Deviation (docs/model.md): eqs. 21-22 print k_hyst for One/Three and k_lin
for Two/Four, the opposite of the text (One follows Start at α_l/2 with
"the elasticity becomes k_lin"); the text is followed, since with eq. 21's
labels Start -> One would not change the stiffness at all.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["tire_elastic"]


@njit_leaf
def tire_elastic(P, branch, alpha_tire, a0, t0):
    """Static part of T̂_tire [N m] (eqs. 20-22) in ``branch`` with branch origin (``a0`` [rad], ``t0`` [N m]);
    ``alpha_tire`` [rad]."""
    if branch == L.TIRE_START:
        return P[L.K_HYST] * alpha_tire
    if branch == L.TIRE_ONE or branch == L.TIRE_THREE:
        return P[L.K_LIN] * (alpha_tire - a0) + t0
    return P[L.K_HYST] * (alpha_tire - a0) + t0
