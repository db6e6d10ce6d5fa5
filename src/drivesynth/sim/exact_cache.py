"""The per-vehicle, per-mode propagators of the exponential path (:mod:`drivesynth.sim.exact`).

For one mode m of H_M with the affine split dx/dt = A_m x + B_m n
(:mod:`drivesynth.models.detailed.linear`) and a fixed step h, the forcing over a step is taken
linear in time, n(s) = n_0 + (s/h) Δn (Δn only in the slow channels), and everything the
integrator needs over the step is a linear or quadratic form of ζ = [x_0; n_0; Δn] (26 numbers):

* x(h) = E ζ and x at the sub-points s_q = q h / NSUB along the guard directions, R_q ζ:
  e^{s Ã} of the augmented system w = [x; n; r], ẇ = Ã w (ẋ = A x + B n, ṅ_slow = r, ṙ = 0),
  r = Δn / h; the exact solution of the affine flow with that forcing (the exponential
  time-differencing scheme ETD2 of Cox and Matthews);
* ∫ ω_e ds and ∫ ω_v ds over the step, for W_in = T_e ∫ ω_e and W_slope = T_slope ∫ ω_v: two
  integrator rows appended to Ã (Â, 28 states) carry them in its exponential;
* W_diss over the step, ζ^T M ζ with M = ∫_0^h e^{s Ã^T} Q e^{s Ã} ds, Q the dissipated power
  z^T Q z of ``linear.dissipation_form`` (zero on the integrator rows): Van Loan's block exponential,
  exp(τ [[−Â^T, Q], [0, Â]]) = [[·, F12], [0, e^{τÂ}]] with (e^{τÂ})^T F12 = ∫_0^τ e^{s Â^T} Q e^{s Â} ds.

One matrix exponential per mode (:data:`EXPM_PER_MODE`): Van Loan's block at the sub-step
τ = h / (NSUB 2^k), doubled to h.  Â is first balanced, a diagonal similarity D^{-1} Â D in powers
of two (exact in floating point; H_M's speeds and twist angles differ by stiffness over inertia, so
balancing takes ‖hÂ‖_1 from thousands to a few), and k ≥ 0 is the least for which ‖τÂ‖ ≤ θ_7 in the
1- and ∞-norms, the bound below which the degree-7 Padé approximant's backward error is under the
unit roundoff (Higham 2005; at 1 ms k = 0 in every mode of the default car, k ≤ 1 on the shipped
diesel).  The approximant is taken in block-triangular form: the (1, 1) block of each power Z^j
is ((−Â)^j)^T and its (1, 2) block P_j is skew for even j and symmetric for odd j, so a power
costs two 28 x 28 products instead of one
56 x 56, and with N = V + U and D = V − U the Padé numerator and denominator, the integral comes
out of the same denominator: (e^{τÂ})^T F12 = D22^{-T} (N12 − D12 e^{τÂ}), D12 = −N12^T.  At that
norm D22 is strictly diagonally dominant, so it is inverted without pivoting.  A doubling is
G_{2s} = G_s G_s and M_{2s} = M_s + G_s^T M_s G_s (the integral over [s, 2s] is the one over
[0, s] carried by G_s); the powers met on the way from h / NSUB to h (G, G², G⁴ at NSUB = 8) give
the sub-point rows, c G^{2^l + q} = (c G^q) G^{2^l} for q < 2^l, NSUB − 1 row-block products in all.
The build is one compiled function without BLAS (no thread pool to hold), its products skipping the
zeros of the augmented system's structure; tens of microseconds per mode.

The arrays store ζ reordered as [p; c]: p = [x_0; n_0,slow; Δn] (NP = 20) changes every step,
c = n_0,const (NC = 6, :data:`CONST`) only at a sample or a transition, so the compiled loop
folds the c-parts into per-sample vectors.

Built on a miss and kept for the life of the process per (parameter vector, h): 15-40 modes are
visited per scenario, each built once.
"""

from __future__ import annotations

import hashlib
import threading

import numpy as np

from drivesynth.base.jit import njit
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed import linear as LN

__all__ = ["CONST", "EXPM_PER_MODE", "NC", "NP", "NSUB", "NZ", "ModeCache", "cache_for", "clear_caches"]

NSUB = 8                       # sub-points per step at which near guards are evaluated (a power of two)
EXPM_PER_MODE = 1              # matrix exponentials per built mode: Van Loan's block at the sub-step
NZ = L.NS + LN.NCH + LN.NVAR   # ζ = [x0; n0; Δn]
NA = NZ + 2                    # Â: ζ's system and the two integrator rows (∫ω_e, ∫ω_v)
CONST = tuple(c for c in range(LN.NCH) if c not in LN.VARYING)
NP = L.NS + 2 * LN.NVAR
NC = len(CONST)
# position in ζ of the reordered [p; c]
_ORDER = np.array(list(range(L.NS)) + [L.NS + c for c in LN.VARYING] + list(range(L.NS + LN.NCH, NZ))
                  + [L.NS + c for c in CONST])
_SLOW_ROWS = np.array([L.NS + c for c in LN.VARYING])
# Padé 7 coefficients of exp and the 1-norm up to which its backward error is below 2^-53 (Higham 2005)
_PADE7 = np.array([17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0])
_THETA7 = 0.9504178996162932
_CAPACITY = 32
_CACHES: dict = {}
if NSUB & (NSUB - 1):
    raise ValueError("NSUB must be a power of two: the sub-points come from the doublings")


@njit
def _mm(a, b, c):
    """c = a b, skipping the zeros of a."""
    n, m = a.shape
    p = b.shape[1]
    for i in range(n):
        for j in range(p):
            c[i, j] = 0.0
        for k in range(m):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(p):
                    c[i, j] += aik * b[k, j]


@njit
def _mtm(a, b, c):
    """c = a^T b, skipping the zeros of a."""
    m, n = a.shape
    p = b.shape[1]
    for i in range(n):
        for j in range(p):
            c[i, j] = 0.0
    for k in range(m):
        for i in range(n):
            aki = a[k, i]
            if aki != 0.0:
                for j in range(p):
                    c[i, j] += aki * b[k, j]


@njit
def _inverse(a, w, out):
    """out = a^{-1} by Gauss-Jordan elimination without pivoting (``a`` strictly diagonally dominant);
    ``w`` is scratch."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            w[i, j] = a[i, j]
            out[i, j] = 0.0
        out[i, i] = 1.0
    for k in range(n):
        inv = 1.0 / w[k, k]
        for j in range(n):
            w[k, j] *= inv
            out[k, j] *= inv
        for i in range(n):
            f = w[i, k]
            if i != k and f != 0.0:
                for j in range(n):
                    w[i, j] -= f * w[k, j]
                    out[i, j] -= f * out[k, j]


@njit
def _balance(a, d):
    """Scale ``a`` in place to D^{-1} a D, D = diag(d) in powers of two, until no row's and column's
    off-diagonal 1-norms are far apart (Parlett and Reinsch; exact in floating point)."""
    n = a.shape[0]
    for i in range(n):
        d[i] = 1.0
    done = False
    while not done:
        done = True
        for i in range(n):
            c = 0.0
            r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(a[j, i])
                    r += abs(a[i, j])
            if c == 0.0 or r == 0.0 or not np.isfinite(c + r):
                continue
            s = c + r
            f = 1.0
            while c < 0.5 * r:
                f *= 2.0
                c *= 4.0
            while c > 2.0 * r:
                f *= 0.5
                c *= 0.25
            if (c + r) / f < 0.95 * s:
                done = False
                d[i] *= f
                for j in range(n):
                    a[i, j] /= f
                    a[j, i] *= f


@njit
def _van_loan_pade7(Y, Qs, G, Mv):
    """G = e^Y and Mv = ∫_0^1 e^{s Y^T} Qs e^{s Y} ds (Qs symmetric, τ folded into Y and Qs) from the
    degree-7 Padé approximant of Van Loan's block [[−Y^T, Qs], [0, Y]] in its block-triangular form
    (module docstring); exact to rounding for max(‖Y‖_1, ‖Y‖_∞) ≤ θ_7."""
    n = Y.shape[0]
    Y2, Y4, Y6 = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    P2, P4, P6 = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    T, T2 = np.empty((n, n)), np.empty((n, n))
    _mm(Y, Y, Y2)
    _mm(Y2, Y2, Y4)
    _mm(Y4, Y2, Y6)
    # P_j, the (1, 2) blocks of the powers: P2 = −Y^T Q + Q Y; P4 = P2 Y2 − (P2 Y2)^T; P6 = P4 Y2 − (P2 Y4)^T,
    # each product formed as Y_j^T P (P skew) to skip the zeros of Y_j
    _mtm(Y, Qs, T)
    for i in range(n):
        for j in range(n):
            P2[i, j] = T[j, i] - T[i, j]
    _mtm(Y2, P2, T)                      # T = −(P2 Y2)^T
    for i in range(n):
        for j in range(n):
            P4[i, j] = T[i, j] - T[j, i]
    _mtm(Y2, P4, T)                      # T = −(P4 Y2)^T
    _mtm(Y4, P2, T2)                     # T2 = −(P2 Y4)^T
    for i in range(n):
        for j in range(n):
            P6[i, j] = T2[i, j] - T[j, i]
    # V = b6 Z^6 + b4 Z^4 + b2 Z^2 + b0, U = Z (b7 Z^6 + b5 Z^4 + b3 Z^2 + b1) = Z Wz
    b = _PADE7
    V22, W22, V12, W12 = Y2, Y4, P2, P4  # the powers are folded in place
    for i in range(n):
        for j in range(n):
            y2, y4, y6 = Y2[i, j], Y4[i, j], Y6[i, j]
            V22[i, j] = b[6] * y6 + b[4] * y4 + b[2] * y2
            W22[i, j] = b[7] * y6 + b[5] * y4 + b[3] * y2
            p2, p4, p6 = P2[i, j], P4[i, j], P6[i, j]
            V12[i, j] = b[6] * p6 + b[4] * p4 + b[2] * p2
            W12[i, j] = b[7] * p6 + b[5] * p4 + b[3] * p2
        V22[i, i] += b[0]
        W22[i, i] += b[1]
    U22 = Y6
    _mm(Y, W22, U22)
    _mtm(W22, Qs, T)                     # (Q W22)^T
    _mtm(Y, W12, T2)                     # Y^T W12
    N12, D22, Di = P6, W22, W12          # U12 = Q W22 − Y^T W12; N = V + U, D = V − U
    for i in range(n):
        for j in range(n):
            N12[i, j] = V12[i, j] + T[j, i] - T2[i, j]
            D22[i, j] = V22[i, j] - U22[i, j]
            G[i, j] = V22[i, j] + U22[i, j]
    _inverse(D22, T, Di)
    _mm(Di, G, T)
    for i in range(n):
        for j in range(n):
            G[i, j] = T[i, j]            # e^Y = D22^{-1} N22
    # ∫ = D22^{-T} (N12 − D12 G), D12 = −N12^T (V12 skew, U12 symmetric): D12 G = −(G^T N12)^T
    _mtm(G, N12, T)
    for i in range(n):
        for j in range(n):
            T2[i, j] = N12[i, j] + T[j, i]
    _mtm(Di, T2, Mv)
    for i in range(n):
        for j in range(i):
            s = 0.5 * (Mv[i, j] + Mv[j, i])
            Mv[i, j] = s
            Mv[j, i] = s


@njit
def _double(G, Mv, T, T2):
    """(G, Mv) of a step s to those of 2s: Mv + G^T Mv G (the integral over [s, 2s]) and G G."""
    n = G.shape[0]
    _mtm(G, Mv, T2)                      # G^T Mv = (Mv G)^T
    for i in range(n):
        for j in range(n):
            T[i, j] = T2[j, i]
    _mtm(G, T, T2)
    for i in range(n):
        for j in range(n):
            Mv[i, j] += T2[i, j]
    _mm(G, G, T)
    for i in range(n):
        for j in range(n):
            G[i, j] = T[i, j]


@njit
def _augmented(P, mode, h, Ai, Qs, C, CR):
    """Â of the mode, balanced in place, its scaling d, and the sub-step's halvings k (module docstring);
    Qs the balanced dissipation form; C and CR the guard directions and their rates."""
    ns, nch = L.NS, LN.NCH
    A = np.zeros((ns, ns))
    B = np.zeros((ns, nch))
    LN.linear_part(P, mode, A, B)
    for r in range(NA):
        for j in range(NA):
            Ai[r, j] = 0.0
    for r in range(ns):
        for j in range(ns):
            Ai[r, j] = A[r, j]
        for j in range(nch):
            Ai[r, ns + j] = B[r, j]
    for k in range(_SLOW_ROWS.shape[0]):
        Ai[_SLOW_ROWS[k], ns + nch + k] = 1.0
    Ai[NZ, L.OMEGA_E] = 1.0
    Ai[NZ + 1, L.OMEGA_V] = 1.0
    LN.direction_rows(P, mode, C)
    for dd in range(LN.NDIR):
        for j in range(ns + nch):
            s = 0.0
            for m in range(ns):
                s += C[dd, m] * Ai[m, j]
            CR[dd, j] = s
    Q = np.zeros((ns + nch, ns + nch))
    LN.dissipation_form(P, mode, Q)
    d = np.empty(NA)
    _balance(Ai, d)
    for r in range(NA):
        for j in range(NA):
            Qs[r, j] = Q[r, j] * d[r] * d[j] if (r < ns + nch and j < ns + nch) else 0.0
    nrm = 0.0
    for j in range(NA):
        sc = 0.0
        sr = 0.0
        for r in range(NA):
            sc += abs(Ai[r, j])
            sr += abs(Ai[j, r])
        nrm = max(nrm, sc, sr)
    nrm *= h / NSUB
    k = 0
    while nrm > _THETA7 and k < 60:
        nrm *= 0.5
        k += 1
    return d, k


@njit
def _build(P, mode, h, i, ET, M, MU, LI, R, C, CR):
    """Compute the propagators of ``mode`` at step ``h`` into entry ``i`` of the cache's arrays."""
    ns, nch, n = L.NS, LN.NCH, NA
    Ai = np.empty((n, n))
    Qs = np.empty((n, n))
    d, k = _augmented(P, mode, h, Ai, Qs, C[i], CR[i])
    tau = h / NSUB / 2.0 ** k
    for r in range(n):
        for j in range(n):
            Ai[r, j] *= tau
            Qs[r, j] *= tau
    G, Mv, T, T2 = np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    _van_loan_pade7(Ai, Qs, G, Mv)
    for _ in range(k):
        _double(G, Mv, T, T2)
    # at h / NSUB: the sub-point rows (c D) G^q, q = 1 .. NSUB − 1, on the way to h
    Yq = np.zeros((NSUB, LN.NDIR, n))
    for dd in range(LN.NDIR):
        for j in range(ns):
            Yq[0, dd, j] = C[i, dd, j] * d[j]
    m = 1
    while m < NSUB:
        for q in range(m):
            _mm(Yq[q], G, Yq[m + q])
        _double(G, Mv, T, T2)
        m *= 2
    # back from the balanced coordinates (D^{-1} Â D), ζ's Δn columns as r = Δn / h, in the [p; c] order
    cs = np.empty(NZ)
    for j in range(NZ):
        cs[j] = (1.0 / h if j >= ns + nch else 1.0) / d[j]
    o = _ORDER
    for a in range(NZ):
        oa = o[a]
        for r in range(ns):
            ET[i, a, r] = G[r, oa] * d[r] * cs[oa]
        for r in range(2):
            LI[i, r, a] = G[NZ + r, oa] * d[NZ + r] * cs[oa]
        for q in range(NSUB - 1):
            for dd in range(LN.NDIR):
                R[i, q, dd, a] = Yq[q + 1, dd, oa] * cs[oa]
        for b in range(NZ):
            ob = o[b]
            M[i, a, b] = 0.5 * (Mv[oa, ob] + Mv[ob, oa]) * cs[oa] * cs[ob]
    for a in range(NP):
        for b in range(NP):
            MU[i, a, b] = 0.0 if b < a else (M[i, a, b] if b == a else 2.0 * M[i, a, b])


class ModeCache:
    """The propagators of the visited modes of one vehicle at one step h [s], in flat arrays the
    compiled loop reads (entry i belongs to ``keys[i]``; ``n`` entries are filled)."""

    def __init__(self, P: np.ndarray, h: float):
        self.P = np.ascontiguousarray(P, float)
        self.h = float(h)
        self.n = np.zeros(1, dtype=np.int64)
        self.built = 0
        self._lock = threading.Lock()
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
        with self._lock:      # (threads sharing a process, e.g. a Dask worker with several: one builder at a time)
            i = int(self.n[0])
            if key in self.keys[:i]:
                return        # built by another thread meanwhile
            if i >= self.keys.shape[0]:
                self._alloc(2 * self.keys.shape[0])
            _build(self.P, np.ascontiguousarray(mode, np.int64), self.h, i, self.ET, self.M, self.MU, self.LI,
                   self.R, self.C, self.CR)
            self.keys[i] = key          # the entry's arrays are complete before its key and the count show it
            self.n[0] = i + 1
            self.built += 1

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
