"""The steady-state Kalman filter of H_m with the road load as a random-walk state (LQR and MPC alike).

Estimator model: H_m's discrete closed-clutch system (x = (alpha_t, omega_e, omega_v), inputs T_e and
the road-load torque T_load at the wheel, both held over the sample) with T_load made a random-walk
state, so that the estimate is unbiased on slopes and with rolling resistance:

    xi = (alpha_t, omega_e, omega_v, T_load),   xi+ = F xi + G T_e + c,   y = H xi = (omega_e, omega_v),

c = -G T_offset (H_m's input is T_e - T_offset).  The filter is the steady-state one in the
current-estimate form, from the DARE of the dual problem:

    xi(k|k) = xi(k|k-1) + M (y - H xi(k|k-1)),   M = P H' (H P H' + R)^-1,

P the prior (predicted) covariance.  Each design states its own process noise Q (engine-torque noise on
the input, the load's random walk) in its own coordinates: the LQR in physical units, the MPC in the
scaled units of its QP.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from drivesynth.base.errors import InputError

__all__ = ["estimator_model", "steady_state_gain"]


def estimator_model(Ad, Bd, T_offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The load-augmented discrete model of the estimator (module docstring).

    Parameters
    ----------
    Ad : array_like, (3, 3)
        H_m's discrete state matrix of x = (alpha_t [rad], omega_e [rad/s], omega_v [rad/s]).
    Bd : array_like, (3, 2)
        H_m's discrete input matrix of (T_e - T_offset, T_load) [N m].
    T_offset : float
        H_m's engine-torque offset [N m].

    Returns
    -------
    F : ndarray, (4, 4)
        The state matrix of xi = (alpha_t, omega_e, omega_v, T_load).
    G : ndarray, (4,)
        The input vector of the engine torque T_e [N m].
    c : ndarray, (4,)
        The constant term -G T_offset.
    H : ndarray, (2, 4)
        The measurement matrix, y = (omega_e, omega_v) [rad/s].
    """
    F = np.zeros((4, 4))
    F[:3, :3] = Ad
    F[:3, 3] = Bd[:, 1]
    F[3, 3] = 1.0
    G = np.zeros(4)
    G[:3] = Bd[:, 0]
    c = np.zeros(4)
    c[:3] = -Bd[:, 0] * T_offset
    H = np.zeros((2, 4))
    H[0, 1] = 1.0
    H[1, 2] = 1.0
    return F, G, c, H


def steady_state_gain(F, H, Q, R, where: str = "estimator",
                      fix: str = "change the estimator noise levels") -> tuple[np.ndarray, np.ndarray]:
    """The steady-state Kalman filter of xi+ = F xi + w, y = H xi + v (current-estimate form).

    Parameters
    ----------
    F : array_like, (n, n)
        The discrete state matrix.
    H : array_like, (p, n)
        The measurement matrix.
    Q : array_like, (n, n)
        The process-noise covariance per sample, in the units of the state squared.
    R : array_like, (p, p)
        The measurement-noise covariance, in the units of the measurements squared.
    where : str
        What the filter is, for the error messages (e.g. ``"estimator (gear 2)"``).
    fix : str
        The remedy the error messages suggest.

    Returns
    -------
    P : ndarray, (n, n)
        The prior covariance, the stabilising solution of the DARE of the dual problem
        (``scipy.linalg.solve_discrete_are(F', H', Q, R)``), symmetric.
    M : ndarray, (n, p)
        The filter gain, xi(k|k) = xi(k|k-1) + M (y - H xi(k|k-1)); Phi M is the predictor gain.

    Raises
    ------
    InputError
        When the Riccati equation has no solution or the filter (I - M H) F is not stable.
    """
    n = F.shape[0]
    try:
        P = sla.solve_discrete_are(F.T, H.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise InputError(f"{where}: the Kalman filter's Riccati equation has no solution ({exc}); "
                         f"fix: {fix}") from None
    P = 0.5 * (P + P.T)
    M = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    rho = max(abs(np.linalg.eigvals((np.eye(n) - M @ H) @ F)))
    if not rho < 1.0:
        raise InputError(f"{where}: the Kalman filter is not stable (spectral radius {rho:.4f}); fix: {fix}")
    return P, M
