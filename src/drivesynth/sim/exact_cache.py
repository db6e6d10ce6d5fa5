"""The per-vehicle, per-mode propagators of the exponential path (:mod:`drivesynth.sim.exact`).

For one mode m of H_M with the affine split dx/dt = A_m x + B_m n
(:mod:`drivesynth.models.detailed.linear`) and a fixed step h, the forcing over a step is taken
linear in time, n(s) = n_0 + (s/h) Δn (Δn only in the slow channels), and everything the
integrator needs over the step is a linear or quadratic form of ζ = [x_0; n_0; Δn] (26 numbers):

* x(h) = E ζ and x at the sub-points s_q = q h / NSUB along the guard directions, R_q ζ:
  e^{s Ã} of the augmented system w = [x; n; r], ẇ = Ã w (ẋ = A x + B n, ṅ_slow = r, ṙ = 0),
  r = Δn / h; the exact solution of the affine flow with that forcing (the exponential
  time-differencing scheme ETD2 of Cox and Matthews);
* ∫ ω_e ds and ∫ ω_v ds (rows of ∫_0^h e^{s Ã} ds), for W_in = T_e ∫ ω_e and W_slope = T_slope ∫ ω_v;
* W_diss over the step, ζ^T M ζ with M = ∫_0^h e^{s Ã^T} Q e^{s Ã} ds (Van Loan's block
  exponential), Q the dissipated power z^T Q z of ``linear.dissipation_form``.

The arrays store ζ reordered as [p; c]: p = [x_0; n_0,slow; Δn] (NP = 20) changes every step,
c = n_0,const (NC = 6, :data:`CONST`) only at a sample or a transition, so the compiled loop
folds the c-parts into per-sample vectors.

Built with ``scipy.linalg.expm`` on a miss and kept for the life of the process per
(parameter vector, h): 15-30 modes are visited per scenario, each built once.
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.linalg
from threadpoolctl import ThreadpoolController

from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed import linear as LN

__all__ = ["CONST", "EXPM_PER_MODE", "NC", "NP", "NSUB", "NZ", "ModeCache", "cache_for", "clear_caches"]

NSUB = 8                       # sub-points per step at which near guards are evaluated
EXPM_PER_MODE = 3              # matrix exponentials per built mode: step (with the integrals), Van Loan, sub-step
NZ = L.NS + LN.NCH + LN.NVAR   # ζ = [x0; n0; Δn]
CONST = tuple(c for c in range(LN.NCH) if c not in LN.VARYING)
NP = L.NS + 2 * LN.NVAR
NC = len(CONST)
# position in ζ of the reordered [p; c]
_ORDER = np.array(list(range(L.NS)) + [L.NS + c for c in LN.VARYING] + list(range(L.NS + LN.NCH, NZ))
                  + [L.NS + c for c in CONST])
_CAPACITY = 32
_CACHES: dict = {}
_THREADS: list = []   # the ThreadpoolController, made once (it scans the loaded libraries)


def _one_blas_thread():
    """A context with BLAS on one thread: the products of 26-52 square matrices are slower threaded."""
    if not _THREADS:
        _THREADS.append(ThreadpoolController())
    return _THREADS[0].limit(limits=1, user_api="blas")


class ModeCache:
    """The propagators of the visited modes of one vehicle at one step h [s], in flat arrays the
    compiled loop reads (entry i belongs to ``keys[i]``; ``n`` entries are filled)."""

    def __init__(self, P: np.ndarray, h: float):
        self.P = np.ascontiguousarray(P, float)
        self.h = float(h)
        self.n = np.zeros(1, dtype=np.int64)
        self.built = 0
        self._alloc(_CAPACITY)

    def _alloc(self, cap):
        old = getattr(self, "keys", None)
        new = {
            "keys": np.full(cap, -1, dtype=np.int64),
            "ET": np.zeros((cap, NZ, L.NS)),                   # E transposed: x(h) = ET^T [p; c]
            "M": np.zeros((cap, NZ, NZ)),                      # W_diss = [p; c]^T M [p; c]
            "MU": np.zeros((cap, NP, NP)),                     # M_pp as 2 triu(M_pp) - diag(M_pp)
            "LI": np.zeros((cap, 2, NZ)),                      # ∫ω_e, ∫ω_v over the step
            "R": np.zeros((cap, NSUB - 1, LN.NDIR, NZ)),       # guard directions at the sub-points
            "C": np.zeros((cap, LN.NDIR, L.NS)),               # guard directions c_dir
            "CR": np.zeros((cap, LN.NDIR, L.NS + LN.NCH)),     # their rates: c_dir [A B]
        }
        if old is not None:
            k = old.shape[0]
            for name, arr in new.items():
                arr[:k] = getattr(self, name)
        for name, arr in new.items():
            setattr(self, name, arr)

    def build(self, key: int, mode: np.ndarray) -> None:
        """Compute and store the propagators of ``mode`` (its :func:`~drivesynth.models.detailed.linear.mode_key`
        is ``key``)."""
        i = int(self.n[0])
        if i >= self.keys.shape[0]:
            self._alloc(2 * self.keys.shape[0])
        h = self.h
        ns, nch = L.NS, LN.NCH
        A = np.zeros((ns, ns))
        B = np.zeros((ns, nch))
        LN.linear_part(self.P, np.asarray(mode, np.int64), A, B)
        Qxn = np.zeros((ns + nch, ns + nch))
        LN.dissipation_form(self.P, np.asarray(mode, np.int64), Qxn)
        C = np.zeros((LN.NDIR, ns))
        LN.direction_rows(self.P, np.asarray(mode, np.int64), C)
        At = np.zeros((NZ, NZ))
        At[:ns, :ns] = A
        At[:ns, ns:ns + nch] = B
        for k, ch in enumerate(LN.VARYING):
            At[ns + ch, ns + nch + k] = 1.0
        # ζ carries Δn, the state r = Δn / h
        S = np.ones(NZ)
        S[ns + nch:] = 1.0 / h
        # x(h) and ∫ω_e, ∫ω_v over the step: two integrator rows appended to Ã
        Ai = np.zeros((NZ + 2, NZ + 2))
        Ai[:NZ, :NZ] = At
        Ai[NZ, L.OMEGA_E] = 1.0
        Ai[NZ + 1, L.OMEGA_V] = 1.0
        with _one_blas_thread():
            F = scipy.linalg.expm(h * Ai)
            E = F[:ns, :NZ] * S
            LI = F[NZ:, :NZ] * S
            self._van_loan_and_subpoints(i, At, Qxn, C, S)
        o = _ORDER
        self.keys[i] = key
        self.ET[i] = E[:, o].T
        self.LI[i] = LI[:, o]
        self.C[i] = C
        self.CR[i] = C @ np.hstack([A, B])
        self.n[0] = i + 1
        self.built += 1

    def _van_loan_and_subpoints(self, i, At, Qxn, C, S):
        """Store W_diss's form M (Van Loan) and the guard directions at the sub-points of entry ``i``."""
        h = self.h
        ns, nch = L.NS, LN.NCH
        # Van Loan: expm([[−Ã^T, Q], [0, Ã]] h) = [[., F12], [0, F22]], ∫ e^{sÃ^T} Q e^{sÃ} ds = F22^T F12
        Qz = np.zeros((NZ, NZ))
        Qz[:ns + nch, :ns + nch] = Qxn
        big = np.zeros((2 * NZ, 2 * NZ))
        big[:NZ, :NZ] = -At.T
        big[:NZ, NZ:] = Qz
        big[NZ:, NZ:] = At
        V = scipy.linalg.expm(h * big)
        M = V[NZ:, NZ:].T @ V[:NZ, NZ:]
        M = 0.5 * (M + M.T) * np.outer(S, S)
        o = _ORDER
        M = M[np.ix_(o, o)]
        self.M[i] = M
        Mpp = M[:NP, :NP]
        self.MU[i] = 2.0 * np.triu(Mpp) - np.diag(np.diag(Mpp))
        Fs = scipy.linalg.expm((h / NSUB) * At)
        Fq = np.eye(NZ)
        for q in range(NSUB - 1):
            Fq = Fs @ Fq
            self.R[i, q] = (C @ (Fq[:ns] * S))[:, o]

    def arrays(self):
        """The arrays the compiled loop reads, in its argument order."""
        return self.keys, self.n, self.ET, self.M, self.MU, self.LI, self.R, self.C, self.CR


def cache_for(P: np.ndarray, h: float) -> ModeCache:
    """The process-wide :class:`ModeCache` of the parameter vector ``P`` at step ``h`` [s]."""
    key = (hashlib.sha1(np.ascontiguousarray(P, float).tobytes()).hexdigest(), float(h))
    c = _CACHES.get(key)
    if c is None:
        if len(_CACHES) > 64:
            _CACHES.clear()
        c = _CACHES[key] = ModeCache(P, h)
    return c


def clear_caches() -> None:
    """Forget every cached propagator (the next run of each vehicle builds its modes again)."""
    _CACHES.clear()
