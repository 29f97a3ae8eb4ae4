# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Choosing the observer gains: the paper's choices, Example 3's closed form, two tuners.

* :func:`paper_design`: the paper's structure (26) / (31) / (41) with the examples' free
  gains (Example 1: g11 = 1000, g22 = 0; Example 2: g11 = g22 = 200; Example 3: the
  closed form of :func:`~dcmotor_observer.model.motors.field_closed_form`).
* :func:`auto_tune` (``observer.tuning: auto``): the least predicted velocity error for
  the declared noise, certified. See below and docs/tuning.md.
* :func:`max_rate_tune` (``observer.tuning: max_rate``): the fastest certified rate
  within a bandwidth bound.

auto: noise-aware, certified
----------------------------
The declared sensors (encoder quantisation q^2/12, current noise) and model noise (the
unmodelled torque and, for current_filtered, the drive current as random walks) give,
for any gain G, the predicted steady-state error of the sampled observer
(:func:`dcmotor_observer.model.noise.predict`). auto minimises the predicted velocity error
variance over every entry of G, subject to the certificate: the error matrix A - GC
must contract in the design's norm at a rate of at least ``min_rate`` [1/s] (and, in the
lyapunov norm, with a peak bound <= max_peak). It starts from the Kalman-Bucy gain of
the error dynamics with a prescribed degree of stability (the Riccati equation of
A + D C + min_rate I, D the injection's output Jacobian, so that every eigenvalue of
A - GC lies left of -min_rate), certifies it (raising the degree of stability if it
falls short), and refines it on the exact discrete prediction by BFGS with the exact
gradient (:func:`dcmotor_observer.model.noise.variance_gradient`), every step certified.
Deterministic; in effect a Kalman filter that keeps its certificate (docs/tuning.md).

max_rate: fastest certificate within a bandwidth
------------------------------------------------
It maximises the certified rate -mu subject to every eigenvalue of A - GC and every free
gain staying below ``max_bandwidth`` [rad/s] (default pi / (10 dt), a decade below
Nyquist), then takes the smallest gains within 1 % of that rate. In the spectral norm
the rate is capped by the mechanical damping Bv / J ((A - GC)_33 = -Bv/J for every G,
docs/derivations.md), so it returns the least gains that reach the cap. The search is
scipy's differential evolution with a fixed seed (deterministic).
"""

from dataclasses import replace
import math
from typing import List, Optional, Tuple

import numpy as np

from .contraction import balancing_weights, log_norm, lyapunov_metric, peak_bound_of, transformed
from .design import MAX_GAIN, ObserverDesign
from .linalg import solve_continuous_are
from .motors import field_closed_form, ObserverModel
from .noise import NoiseInputs, variance_gradient
from ..errors import FieldError


def paper_design(model: ObserverModel, **kwargs) -> ObserverDesign:
    """Return the design with the paper's gains for this model (see module docstring)."""
    return ObserverDesign(model=model, gains=tuple(model.paper_gains), **kwargs)


def closed_form_gains(model: ObserverModel, lambda3: Optional[float] = None) -> Tuple[float, ...]:
    """Return Example 3's closed-form gains (field-controlled motor only)."""
    if model.name != 'field':
        raise FieldError('ObserverDesign.tuning', 'closed_form',
                         f'is Example 3 (field-controlled motor); this motor is '
                         f'{model.params.kind!r} with model {model.name!r}')
    return field_closed_form(model.params, lambda3)


def default_bandwidth(dt: float) -> float:
    """Return pi / (10 dt) [rad/s]: a decade below the Nyquist rate of sample period dt [s]."""
    if not dt > 0:
        raise FieldError('ObserverDesign.dt', dt, 'must be > 0')
    return math.pi / (10.0 * dt)


# ------------------------------------------------------------------------- auto


def kalman_bucy_gain(system, noise: NoiseInputs, dt: float, shift: float
                     ) -> Tuple[np.ndarray, np.ndarray]:
    """Return (G, P): the Kalman-Bucy gain of the error dynamics, stability degree ``shift``.

    The error of the observer (2) obeys e' = (A - GC) e + w - (G + D) v, D = dg/dy: the
    output noise v also reaches it through the injection. With K = G + D that is the
    Kalman-Bucy problem of A + D C, whose optimal gain is K = P C^T R^-1, P the Riccati
    solution of A + D C + shift I (every eigenvalue of A - GC then lies left of
    -shift). Discrete noise of variance s^2 per sample is white noise of intensity s^2
    dt; the noise of inputs is process noise. Solved in units that balance the noise
    (Riccati equations of badly scaled models fail otherwise). P also certifies the
    result: (A - GC) P + P (A - GC)^T <= -2 shift P (docs/tuning.md).
    """
    D = noise.output_jacobian
    A = system.A + D @ system.C
    C = system.C
    n = A.shape[0]
    R = np.diag(np.maximum(np.asarray(noise.output_std, dtype=float) ** 2 * dt, 1e-300))
    E = noise.input_effect
    Q = noise.process + E @ E.T * dt
    # scale states so that the diagonal of the stationary error is of order one
    d = np.sqrt(np.maximum(np.diag(Q), 0.0))
    for i, c in enumerate(C.T):
        if np.any(c):  # measured states: their noise level
            d[i] = max(d[i], float(np.sqrt(np.max(np.diag(R)[c != 0]) / dt)))
    scale = np.where(d > 0, d, max(float(np.max(d)) if np.any(d) else 1.0, 1e-300))
    Dm, Di = np.diag(1.0 / scale), np.diag(scale)
    As = Dm @ A @ Di + shift * np.eye(n)
    Cs = C @ Di
    Qs = Dm @ Q @ Dm + 1e-12 * np.eye(n)
    with np.errstate(all='ignore'):
        Ps = solve_continuous_are(As.T, Cs.T, Qs, R)
    K = Di @ Ps @ Cs.T @ np.linalg.inv(R)
    return K - D, Di @ Ps @ Di


class _Region:
    """Where auto searches: the eigenvalues, and the certificate, of candidate gains.

    ``inside(G)``: every eigenvalue of A - GC left of -min_rate and within pi/dt (cheap);
    ``certified(G)``: A - GC contracts at min_rate or faster in the design's norm (lyapunov:
    a P-norm within the peak bound). The metric that certified the last candidate is tried
    first (one symmetric eigenvalue problem); only when it fails is a new one searched.
    """

    def __init__(self, design: ObserverDesign, min_rate: float, dt: float):
        self.design, self.min_rate, self.nyquist = design, min_rate, math.pi / dt
        self.metric: Optional[np.ndarray] = None
        self.searches = 0  # metric searches (the warm metric did not do)

    def spectrum(self, G: np.ndarray) -> Tuple[float, float]:
        """Return (the largest |lambda|, the largest Re lambda) of A - GC [1/s]."""
        eig = np.linalg.eigvals(self.design.system.error_matrix(G))
        return float(np.max(np.abs(eig))), float(np.max(eig.real))

    def inside(self, G: np.ndarray) -> bool:
        peak, slowest = self.spectrum(G)
        return slowest < -self.min_rate and peak <= self.nyquist

    def certified(self, G: np.ndarray) -> bool:
        d = self.design
        M = d.system.error_matrix(G)
        if d.norm != 'lyapunov':
            return replace(d, gain_matrix=G, gains=()).rate() >= self.min_rate
        w = d.weights_for_system()
        w = balancing_weights(M) if w is None else w
        T = self.metric
        if T is not None and peak_bound_of(T, w) <= d.max_peak and \
                -log_norm(transformed(M, T)) >= self.min_rate:
            return True
        self.searches += 1
        T = lyapunov_metric(M, max_peak=d.max_peak, weights=d.weights_for_system(),
                            candidates=16, hints=() if T is None else (T,),
                            rate=self.min_rate)
        if T is None:
            return False
        self.metric = T
        return True


def _line_search(f, certified, p: np.ndarray, fp: float, step: np.ndarray, slope: float):
    """Return (q, f(q), its gradient) of the first halving of ``step`` that is accepted.

    Accepted: the objective falls enough (Armijo, 1e-4 of the slope) and ``certified(q)``.
    None when the step shrinks below 1e-10 or the certificate refuses it three times (the
    optimum is then on the edge of the certified region: see :func:`_refine`).
    """
    t, refused = 1.0, 0
    while t > 1e-10 and refused < 3:
        q = p + t * step
        fq, gq = f(q)
        if gq is not None and fq <= fp + 1e-4 * t * slope:
            if certified(q):
                return q, fq, gq
            refused += 1  # at the edge of the certified region: stop there
        t *= 0.5
    return None


def _bfgs_update(Hinv: np.ndarray, sv: np.ndarray, yv: np.ndarray) -> np.ndarray:
    """Return the BFGS update of the inverse Hessian for the step sv and gradient change yv.

    Unchanged when the curvature sv . yv is not positive enough (1e-12 of |sv| |yv|).
    """
    sy = float(sv @ yv)
    if sy > 1e-12 * float(np.linalg.norm(sv) * np.linalg.norm(yv)):
        rho = 1.0 / sy
        Ik = np.eye(len(sv))
        Hinv = (Ik - rho * np.outer(sv, yv)) @ Hinv @ (Ik - rho * np.outer(yv, sv)) + \
            rho * np.outer(sv, sv)
    return Hinv


def _refine(system, G0: np.ndarray, dt: float, noise: NoiseInputs, velocity: int,
            region: _Region, iterations: int) -> np.ndarray:
    """Minimise the predicted velocity variance from a certified G0 (BFGS, exact gradient).

    Every entry of G moves on its own scale (the magnitude of its row and column in G0);
    the objective is the log of the variance (:func:`dcmotor_observer.model.noise.
    variance_gradient`); a step that leaves the region or does not decrease the objective
    enough (Armijo) is halved, so every iterate is certified. A line search refused three
    times by the certificate ends the search: the optimum is then on the edge of the
    certified region, and creeping along it costs a metric search per step for little
    (measured on the shipped field motor: 0.06 % of the predicted error for 2 x the time).
    Deterministic.
    """
    n, m = G0.shape
    scale = np.maximum(np.abs(G0), 1e-6 * np.max(np.abs(G0), axis=1, keepdims=True) + 1e-12)

    def f(p):
        G = G0 + scale * p.reshape(n, m)
        if not region.inside(G):
            return math.inf, None
        v, g = variance_gradient(system, G, dt, noise, velocity)
        if not (math.isfinite(v) and v > 0):
            return math.inf, None
        return math.log(v), (scale * g).ravel() / v

    k = n * m
    p = np.zeros(k)
    fp, g = f(p)
    if g is None:
        return G0
    Hinv = np.eye(k)
    for _ in range(iterations):
        step = -Hinv @ g
        slope = float(g @ step)
        if slope >= 0:  # not a descent direction: restart from the gradient
            Hinv = np.eye(k)
            step, slope = -g, -float(g @ g)
        accepted = _line_search(f, lambda q: region.certified(G0 + scale * q.reshape(n, m)),
                                p, fp, step, slope)
        if accepted is None:
            break
        q, fq, gq = accepted
        Hinv = _bfgs_update(Hinv, q - p, gq - g)
        # the variance fell by less than 0.01 %: near enough; or it is no longer a physical
        # quantity (a noise model with next to no noise: std below 1e-12 of its unit)
        done = fp - fq < 1e-4 or fq < math.log(1e-24)
        p, fp, g = q, fq, gq
        if done:
            break
    return G0 + scale * p.reshape(n, m)


def _check_reachable(design: ObserverDesign, noise: NoiseInputs, dt: float,
                     min_rate: float) -> None:
    """Refuse, before any search, a min_rate the sampling or the norm rules out, or no noise.

    Beyond half the Nyquist rate; in the spectral norm beyond Bv/J when the velocity is not
    measured; and an output without declared noise (auto weighs by it).
    """
    system = design.system
    nyquist = math.pi / dt
    if min_rate >= 0.5 * nyquist:
        raise FieldError('ObserverDesign.min_rate', min_rate,
                         f'cannot be certified: it is beyond half the Nyquist rate pi/dt = '
                         f'{nyquist:.4g} 1/s of the sample period {dt:g} s')
    v = design.model.velocity_index
    cap = -float(system.A[v, v])
    if design.norm == 'spectral' and not np.any(system.C[:, v]) and min_rate >= cap:
        raise FieldError('ObserverDesign.min_rate', min_rate,
                         f'cannot be certified in the spectral norm: the velocity is not '
                         f'measured, so (A - GC)_vv = -Bv/J = {-cap:.4g} 1/s for every G and '
                         f'the rate is at most {cap:.4g} 1/s; use certificate_norm: lyapunov '
                         'or a lower observer.min_rate')
    std = np.asarray(noise.output_std, dtype=float)
    for name, sj in zip(system.output_names, std):
        if not sj > 0:
            what, source = ('the position', 'sensors.position_noise_std or '
                            'sensors.encoder_counts_per_rev') if name == 'position' else \
                ('from a current', 'sensors.current_noise_std')
            raise FieldError('ObserverDesign.tuning', 'auto',
                             f'needs the noise of every measured output, and that of {name} '
                             f'({what}) is {sj:g}: auto weighs each measurement by its noise; '
                             f'declare it ({source}), or use tuning paper or manual')


def _refined(design: ObserverDesign, G0: np.ndarray, dt: float, noise: NoiseInputs,
             min_rate: float, region: _Region, maxiter: int) -> np.ndarray:
    """Return G0 refined (:func:`_refine`), refused when its gains are beyond MAX_GAIN."""
    G = _refine(design.system, G0, dt, noise, design.model.velocity_index, region, maxiter)
    big = float(np.max(np.abs(G), initial=0.0))
    if big > MAX_GAIN:
        raise FieldError('ObserverDesign.min_rate', min_rate,
                         f'needs gains up to {big:.3g}, beyond the +-{MAX_GAIN:g} a '
                         'sampled observer can use: lower observer.min_rate')
    return G


def _uncertified(design: ObserverDesign, min_rate: float, last: Optional[float]) -> FieldError:
    """Return the error of a min_rate no gain reached: the best rate found, what to change."""
    if last is not None and 0 < last < min_rate:
        found = (f'the best certified rate found was {last:.4g} 1/s in the {design.norm} norm '
                 f'(max_peak {design.max_peak:g})')
        changes = [f'lower observer.min_rate to {last:.3g} or less']
    else:
        found = (f'no gain found contracts at {min_rate:g} 1/s in the {design.norm} norm '
                 f'(max_peak {design.max_peak:g})')
        changes = ['lower observer.min_rate']
    changes.append('raise observer.max_peak')
    if design.norm != 'lyapunov':
        changes.append('use certificate_norm: lyapunov')
    return FieldError('ObserverDesign.min_rate', min_rate,
                      f'cannot be certified: {found}; {", ".join(changes[:-1])} or '
                      f'{changes[-1]}')


def _auto_gain(design: ObserverDesign, noise: NoiseInputs, dt: float, min_rate: float,
               maxiter: int) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Return (G, the metric that certified it): a certified Kalman-Bucy start, refined.

    Up to 8 starts, the stability degree doubled (plus 1 1/s) after each start that is not
    certified at min_rate (module docstring).
    """
    _check_reachable(design, noise, dt, min_rate)
    system = design.system
    shift = float(min_rate)
    nyquist = math.pi / dt
    region = _Region(design, min_rate, dt)
    last = None
    for attempt in range(8):
        try:
            G0, _ = kalman_bucy_gain(system, noise, dt, shift)
        except (np.linalg.LinAlgError, ValueError) as e:
            if attempt:
                break  # the degree of stability asked is past what the Riccati solver takes
            raise FieldError('ObserverDesign.tuning', 'auto',
                             f'found no Kalman-Bucy gain for this model and noise ({e})') from e
        if not np.all(np.isfinite(G0)):
            break  # a faster shift only asks for larger gains
        peak, slowest = region.spectrum(G0)
        if slowest < -min_rate and peak <= nyquist and region.certified(G0):
            return _refined(design, G0, dt, noise, min_rate, region, maxiter), region.metric
        if np.max(np.abs(G0), initial=0.0) > MAX_GAIN:
            break  # a faster shift only asks for larger gains
        if peak > nyquist:
            if attempt == 0:  # the slowest gain asked for is already too fast
                raise FieldError('ObserverDesign.min_rate', min_rate,
                                 f'cannot be reached at this sample period: the gains that '
                                 f'fast put an eigenvalue of A - GC at |lambda| = {peak:.4g} '
                                 f'1/s, beyond pi/dt = {nyquist:.4g} 1/s of the sample period; '
                                 'sample faster, or lower observer.min_rate (the declared '
                                 'noise alone may ask for this bandwidth)')
            break  # faster shifts only move the eigenvalues further out
        last = replace(design, gain_matrix=G0, gains=()).rate(candidates=48)
        shift = 2.0 * shift + 1.0
    raise _uncertified(design, min_rate, last)


_CACHE: dict = {}


def clear_cache() -> None:
    """Forget the designs :func:`auto_tune` found (the next call searches again)."""
    _CACHE.clear()


def _hashable(noise: NoiseInputs) -> tuple:
    return tuple(tuple(np.asarray(x, dtype=float).ravel().tolist()) if np.ndim(x) <= 1 else
                 tuple(map(tuple, np.asarray(x, dtype=float).tolist())) for x in
                 (noise.output_std, noise.output_jacobian, noise.input_effect, noise.process))


def auto_tune(design: ObserverDesign, noise: NoiseInputs, dt: float, min_rate: float = 1.0,
              maxiter: int = 200) -> ObserverDesign:
    """Return ``design`` with the full gain matrix the module docstring describes.

    The result is cached per design and noise (the search takes 5 to 20 ms here).
    """
    if not dt > 0:
        raise FieldError('ObserverDesign.dt', dt, 'must be > 0')
    if design.estimate_load and design.norm != 'lyapunov':
        raise FieldError('ObserverDesign.norm', design.norm,
                         'cannot certify a load state (its diagonal entry of A - GC is 0): '
                         'auto with observer.estimate_load needs certificate_norm: lyapunov')
    base = replace(design, gain_matrix=None, velocity_gain=0.0, load_gain=0.0, dt=dt,
                   gains=tuple(design.model.paper_gains))
    key = (design.model.params, design.model.name, base.estimate_load, base.norm,
           None if base.weights is None else tuple(base.weights), base.max_peak, float(dt),
           float(min_rate), _hashable(noise), int(maxiter))
    if key not in _CACHE:
        if len(_CACHE) >= 32:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _auto_gain(base, noise, dt, min_rate, maxiter)
    G, T = _CACHE[key]
    return replace(base, gain_matrix=np.array(G), gains=(),
                   metric=None if T is None else np.array(T))


# ------------------------------------------------------------------------- max_rate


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

    Over the bandwidth bound: 2 * _PENALTY + excess. Within it but not contracting:
    _PENALTY + spectral abscissa, so the search still sees which way the error dynamics
    become more stable.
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


def max_rate_tune(design: ObserverDesign, dt: float, max_bandwidth: Optional[float] = None,
                  maxiter: int = 60, seed: int = 0) -> ObserverDesign:
    """Return ``design`` with free gains tuned for the fastest certified rate (see above).

    dt [s]: the sample period; max_bandwidth [rad/s] defaults to pi / (10 dt). Tuned: the
    structure's free gains; in the 'lyapunov' or 'weighted' norm also ``velocity_gain``;
    with load estimation also ``load_gain``.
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
    base = replace(design, gain_matrix=None, dt=dt, velocity_gain=0.0, load_gain=0.0,
                   gains=tuple(design.model.paper_gains))

    def objective(p):
        return _score(_unpack(base, p, extra), bw)

    start = np.array(list(design.model.paper_gains) + [0.0] * len(extra))
    start = np.clip(start, [b[0] for b in bounds], [b[1] for b in bounds])
    from scipy.optimize import differential_evolution  # the only use of scipy here
    res = differential_evolution(objective, bounds, seed=seed, maxiter=maxiter, tol=1e-8,
                                 polish=False, x0=start, init='sobol')
    best = np.array(res.x)
    best_score = objective(best)
    if best_score >= 0:
        raise FieldError('ObserverDesign.max_bandwidth', bw,
                         'rad/s admits no contracting gains (tuning max_rate)')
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
