"""Semi-axle with backlash (paper Sec. 2.6, eqs. 13-17, Fig. 14).

    k_sma = 4 k_l k_r / (k_l + k_r)                                            (eq. 13)
    Free          |α_diff - α_w| <= α:  T_sma = 0                               (eq. 14)
    Coupled-Up    α_diff - α_w > α:     T_sma = k_sma(α_diff - α_w - α) + b_sma(ω_diff - ω_w)   (eq. 15)
    Coupled-Down  α_diff - α_w < -α:    T_sma = k_sma(α_diff - α_w + α) + b_sma(ω_diff - ω_w)   (eq. 16)
    dα_diff/dt = ω_diff, dα_w/dt = ω_w                                         (eq. 17)

Only the difference α_dw = α_diff - α_w enters eqs. 14-16, so it is the one
state (the paper's count of 12 continuous states).  α is the half gap.
The side (Down / Free / Up) is a mode switched at the located contact;
the relative speed ω_diff - ω_w at contact is logged as the impact speed.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["sma_elastic", "t_sma"]


@njit_leaf
def t_sma(P, seg, alpha_dw, domega):
    """Semi-axle torque T_sma (eqs. 14-16) [N m] in side ``seg``: 0 Coupled-Down, 1 Free, 2 Coupled-Up.

    ``alpha_dw`` = α_diff - α_w [rad], ``domega`` = ω_diff - ω_w [rad/s].
    """
    if seg == 1:
        return 0.0
    a = P[L.ALPHA_BL]
    if seg == 2:
        return P[L.K_SMA] * (alpha_dw - a) + P[L.B_SMA] * domega
    return P[L.K_SMA] * (alpha_dw + a) + P[L.B_SMA] * domega


@njit_leaf
def sma_elastic(P, seg, alpha_dw):
    """The elastic part k_sma (α_dw ∓ α) of eqs. 15-16 in side ``seg`` (0 in Free) [N m]; ``alpha_dw`` [rad]."""
    if seg == 1:
        return 0.0
    a = P[L.ALPHA_BL]
    if seg == 2:
        return P[L.K_SMA] * (alpha_dw - a)
    return P[L.K_SMA] * (alpha_dw + a)
