"""How sure a verdict over sampled cases is: the Clopper-Pearson bound on the violation probability.

A campaign draws n cases where a requirement applies and k of them fail. Whatever the verdict, the
cases are a sample of the campaign's box, not the box: the one-sided Clopper-Pearson bound says how
large the probability that a case drawn the same way violates the requirement can still be, at the
stated confidence (95 % by default). It is exact (no normal approximation) and conservative:

    p_upper = 1                                 for k = n
    p_upper = Beta^-1(confidence; k + 1, n - k)  otherwise

so that n = 100, k = 0 gives 2.95 % (the "rule of three", 3/n, is its approximation) and a PASS over
59 clean draws is the least that bounds the violation probability below 5 %.

What the bound cannot promise: it speaks of the distribution the campaign draws from, not of the worst
point in the box (a search for the worst case answers that), and nothing of inputs outside the box.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

from scipy.stats import beta

__all__ = ["CONFIDENCE", "MIN_DRAWS", "clopper_pearson_upper", "draws_for_bound", "thin_operating_points"]

#: The confidence of every bound the verification states.
CONFIDENCE = 0.95

#: Fewer clean draws than this at an operating point cannot bound its violation probability below 5 %
#: at 95 % confidence (:func:`draws_for_bound` of 0.05).
MIN_DRAWS = 59


def clopper_pearson_upper(k: int, n: int, confidence: float = CONFIDENCE) -> float | None:
    """The one-sided Clopper-Pearson upper bound on a failure probability.

    Parameters
    ----------
    k : int
        Failing cases (0 <= k <= n).
    n : int
        Cases drawn.
    confidence : float
        The bound's confidence level, in (0, 1).

    Returns
    -------
    float or None
        The probability p_upper (dimensionless, 0..1) such that P(failure) <= p_upper holds with the given
        confidence; None for n = 0 (no evidence at all).

    Examples
    --------
    >>> round(clopper_pearson_upper(0, 100), 4)
    0.0295
    """
    if not (0.0 < confidence < 1.0):
        raise ValueError(f"confidence {confidence!r} must lie in (0, 1)")
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"need 0 <= k <= n, got k = {k}, n = {n}")
    if n == 0:
        return None
    if k == n:
        return 1.0
    return float(beta.ppf(confidence, k + 1, n - k))


def draws_for_bound(p_max: float, confidence: float = CONFIDENCE) -> int:
    """The fewest clean draws (k = 0) whose Clopper-Pearson bound is at most ``p_max``.

    Parameters
    ----------
    p_max : float
        The bound to reach, in (0, 1).
    confidence : float
        The bound's confidence level.

    Returns
    -------
    int
        n = ceil(ln(1 - confidence) / ln(1 - p_max)) (for k = 0 the bound is 1 - (1 - confidence)^(1/n)).
    """
    if not (0.0 < p_max < 1.0):
        raise ValueError(f"p_max {p_max!r} must lie in (0, 1)")
    n = math.ceil(math.log(1.0 - confidence) / math.log(1.0 - p_max))
    while clopper_pearson_upper(0, n, confidence) > p_max:   # guard the rounding of the closed form
        n += 1
    return n


def _plain(v):
    """A row's gear or speed as a dictionary key: a number, or None where it is undefined (NaN)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(f) else (int(f) if f.is_integer() else f)


def thin_operating_points(rows: Sequence[dict], min_draws: int = MIN_DRAWS) -> dict:
    """The operating points of a campaign with fewer than ``min_draws`` cases.

    An operating point is a (controller, scenario, gear, speed) of the case rows; its cases are its
    draws over the campaign's parameter spread.

    Parameters
    ----------
    rows : sequence of dict
        Case rows (``controller``, ``scenario``, ``gear``, ``speed_kmh``).
    min_draws : int
        The stated number of draws.

    Returns
    -------
    dict
        ``min_draws``, ``n_points``, ``n_thin`` and ``points``: the thin ones, each with its ``draws``,
        fewest first.
    """
    count = Counter((str(r["controller"]), str(r["scenario"]), _plain(r["gear"]), _plain(r["speed_kmh"]))
                    for r in rows)
    thin = sorted(((n, key) for key, n in count.items() if n < min_draws), key=lambda t: (t[0], str(t[1])))
    return {
        "min_draws": int(min_draws), "n_points": len(count), "n_thin": len(thin),
        "points": [{"controller": c, "scenario": s, "gear": g, "speed_kmh": v, "draws": int(n)}
                   for n, (c, s, g, v) in thin],
    }
