"""Choosing the observer gains: the paper's choices, Example 3's closed form, a tuner.

* :func:`paper_design`: the paper's structure (26) / (31) / (41) with the
  examples' free gains (Example 1: g11 = 1000, g22 = 0; Example 2:
  g11 = g22 = 200; Example 3: the closed form of :func:`field_closed_form`).
* :func:`auto_tune`: picks the free gains for a motor and a sample period.

What :func:`auto_tune` optimises, and why
-----------------------------------------
It maximises the *certified* rate -mu (the log norm of A - GC in the chosen
norm, so a guaranteed ||e(t)|| <= peak * exp(-rate t) ||e(0)||, not just an
eigenvalue) subject to a bandwidth bound: every eigenvalue of A - GC and
every free gain of the paper's structure has magnitude at most
``max_bandwidth`` [rad/s], by default pi / (10 dt), a decade below the
Nyquist rate pi / dt of the sample period dt. The gain magnitude is the
noise amplification: an observer of bandwidth wb passes encoder
quantisation q [rad] to the velocity as roughly q * wb [rad/s] (a 4096
count encoder at wb = 314 rad/s: about 0.5 rad/s), so the bound trades
convergence speed for noise. Raise it for clean sensors.

Among gains reaching 99 % of the best rate it then takes the smallest ones
(shrinking each gain towards zero while the rate stays), because a faster
certificate bought with more gain is only more noise. In the spectral norm
the rate is capped by the mechanical damping Bv / J (NOTES.md: (A - GC)_33 =
-Bv/J for every G), so the tuner returns the least gains that reach the
cap. In the 'lyapunov' norm (needed for load estimation) the extra velocity
and load gains are tuned too, for a faster rate at the price of the peak
bound sqrt(cond(P)) <= max_peak.

The search is scipy's differential evolution with a fixed seed: the result
is deterministic for a given motor and settings.
"""

from dataclasses import replace
import math
from typing import List, Optional, Tuple

import numpy as np
from scipy.optimize import differential_evolution

from .design import ObserverDesign
from .motors import field_closed_form, ObserverModel


def paper_design(model: ObserverModel, **kwargs) -> ObserverDesign:
    """Return the design with the paper's gains for this model (see module docstring)."""
    return ObserverDesign(model=model, gains=tuple(model.paper_gains), **kwargs)


def closed_form_gains(model: ObserverModel, lambda3: Optional[float] = None) -> Tuple[float, ...]:
    """Return Example 3's closed-form gains (field-controlled motor only)."""
    if model.name != 'field':
        raise ValueError(
            f'observer.tuning: closed_form is Example 3 (field-controlled motor); '
            f'this motor is {model.params.kind!r} with model {model.name!r}')
    return field_closed_form(model.params, lambda3)


def default_bandwidth(dt: float) -> float:
    """Return pi / (10 dt) [rad/s]: a decade below the Nyquist rate of sample period dt [s]."""
    if not dt > 0:
        raise ValueError(f'observer.sample_period: {dt!r} must be > 0')
    return math.pi / (10.0 * dt)


# The extra gains span many decades (velocity gain ~ bandwidth^2 [1/s^2], load gain
# ~ bandwidth^3 [1/s^3]) and either sign (the field motor's velocity enters its output
# through -a2), so they are searched in a signed log scale: g = sign(q) 10^(|q| - 2).
def _signed_log(q: float) -> float:
    return math.copysign(10.0 ** (abs(q) - 2.0), q)


def _unpack(design: ObserverDesign, p: np.ndarray, extra: List[str]) -> ObserverDesign:
    k = len(design.model.free_gain_names)
    changes = {'gains': tuple(float(v) for v in p[:k])}
    for name, q in zip(extra, p[k:]):
        changes[name] = _signed_log(float(q))
    return replace(design, **changes)


_PENALTY = 1e6


def _score(design: ObserverDesign, bandwidth: float) -> float:
    """Return -(certified rate) when contracting; else a penalty that guides the search.

    Over the bandwidth bound: 2 * _PENALTY + excess. Within it but not
    contracting: _PENALTY + spectral abscissa, so the search still sees which
    way the error dynamics become more stable.
    """
    M = design.error_matrix
    eig = np.linalg.eigvals(M)
    gains = max(abs(g) for g in design.gains)
    excess = max(float(np.max(np.abs(eig))), gains) - bandwidth
    if excess > 0:
        return 2 * _PENALTY + excess
    rate = design.rate()
    if rate > 0:
        return -rate
    return _PENALTY + float(np.max(eig.real))


def auto_tune(design: ObserverDesign, dt: float, max_bandwidth: Optional[float] = None,
              maxiter: int = 60, seed: int = 0) -> ObserverDesign:
    """Return ``design`` with free gains tuned as the module docstring explains.

    dt [s]: the sample period; max_bandwidth [rad/s] defaults to pi / (10 dt).
    Tuned: the structure's free gains; in the 'lyapunov' or 'weighted' norm
    also ``velocity_gain``; with load estimation also ``load_gain``.
    """
    bw = default_bandwidth(dt) if not max_bandwidth else float(max_bandwidth)
    k = len(design.model.free_gain_names)
    bounds = [(-bw, bw)] * k
    extra: List[str] = []
    if design.norm != 'spectral':
        extra.append('velocity_gain')
        q = 2.0 + 2.0 * math.log10(bw)
        bounds.append((-q, q))
    if design.estimate_load:
        extra.append('load_gain')
        q = 2.0 + 3.0 * math.log10(bw)
        bounds.append((-q, q))
    base = replace(design, gain_matrix=None, dt=dt)

    def objective(p):
        return _score(_unpack(base, p, extra), bw)

    start = np.array(list(design.model.paper_gains) + [0.0] * len(extra))
    start = np.clip(start, [b[0] for b in bounds], [b[1] for b in bounds])
    res = differential_evolution(objective, bounds, seed=seed, maxiter=maxiter, tol=1e-8,
                                 polish=False, x0=start, init='sobol')
    best = np.array(res.x)
    best_score = objective(best)
    if best_score >= 0:
        raise ValueError(
            f'observer.tuning: auto found no contracting gains within the bandwidth bound '
            f'{bw:.6g} rad/s (observer.max_bandwidth)')
    target = best_score * 0.99  # scores are negative rates: 99 % of the best rate
    # shrink each gain towards zero while the rate stays within 1 % of the best
    for i in range(len(best)):
        # paper gains scale linearly to 0; extra gains shrink |q| in the signed-log scale
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            trial = best.copy()
            trial[i] = best[i] * mid
            if objective(trial) <= target:
                hi = mid
            else:
                lo = mid
        best[i] *= hi
    return _unpack(base, best, extra)
