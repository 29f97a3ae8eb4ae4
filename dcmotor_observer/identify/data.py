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

"""The samples a fit takes: in order, on the drive's regular grid, gated, checked.

A recording (``t`` [s], ``position`` [rad], ``armature_current`` [A], maybe
``armature_voltage`` [V] and ``field_current`` [A]) reaches the fits as :class:`Data`:
samples in stamp order on the grid of the drive's period (a lost or non-finite sample
interpolated, a long gap cutting the run to its longest stretch, wrapped positions
unwrapped), at most a given length of a long recording (its most excited stretch), the
current's outliers gated, the encoder quantum and the current noise measured, and the
recordings that cannot identify a motor refused (:class:`.result.IdentificationError`).
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple
import warnings

import numpy as np
from scipy.signal import butter, filtfilt

from .result import Identification, IdentificationError
from .stats import robust_std
from ..estimation.limits import Limits
from ..estimation.timing import Clock, wraps

MIN_SECONDS = 2.0
MIN_SAMPLES = 1000
MAX_FILL = 20  # [samples]: a gap of at most this many is filled; longer ones split the run


@dataclass
class Data:
    """The prepared samples (SI units) and what the fits need to know of them."""

    t: np.ndarray
    y: np.ndarray  # position relative to the first sample [rad]
    current: np.ndarray  # outlier-gated armature current [A]
    torque_input: np.ndarray  # u(i): i, i^2 or iw it
    field: Optional[np.ndarray]
    voltage: Optional[np.ndarray]
    w_smooth: np.ndarray
    dt: float
    q: float
    R_theta: float
    sigma_i: float
    burn: int
    train: slice
    test: slice


def encoder_quantum(position: np.ndarray, max_divisor: int = 256) -> Tuple[float, bool]:
    """Return (quantum [rad], quantised?) of recorded positions.

    The quantum is the largest q that divides every spacing of the distinct recorded
    values (to 1e-3 of q): a fast motor may skip counts between samples, so the smallest
    spacing is a multiple of the count; q is searched as that spacing over 1, 2, ... .
    """
    u = np.unique(position)
    if len(u) < 3:
        return math.nan, False
    d = np.diff(u)
    d = d[d > 1e-12 * max(1.0, float(np.max(np.abs(u))))]
    if len(d) == 0:
        return math.nan, False
    d0 = float(np.min(d))
    span = (u - u[0])
    for k in range(1, max_divisor + 1):
        q = d0 / k
        steps = span / q
        if np.max(np.abs(steps - np.round(steps))) < 1e-3:
            # refine q on the whole span (averages the float rounding of the positions)
            n = np.round(steps)
            q = float(np.dot(n, span) / max(np.dot(n, n), 1e-300))
            return q, True
    return d0, False


def smoothed_velocity(t: np.ndarray, position: np.ndarray, cutoff: float = 20.0) -> np.ndarray:
    """Return a zero-phase low-passed finite difference of the position [rad/s]."""
    dt = float(np.median(np.diff(t)))
    w = np.gradient(position, t)
    fc = min(cutoff, 0.4 / dt)
    b, a = butter(2, fc * 2 * dt)
    return filtfilt(b, a, w)


def median_gate(x: np.ndarray, sigma: float, threshold: float = 5.0,
                window: int = 7) -> Tuple[np.ndarray, int]:
    """Replace outliers by the median of their neighbours (a Hampel filter).

    A value is an outlier when it is further from the median of its window than
    threshold x max(sigma, 1.4826 MAD of the window): the window's own spread keeps a
    ramp or a step of the signal from being taken for outliers. Offline, so the window is
    centred (the live gate, estimator.OutlierGate, looks back only).
    """
    if not sigma > 0 or len(x) <= window:
        return x.copy(), 0
    h = window // 2
    pad = np.concatenate([np.full(h, np.nan), x, np.full(h, np.nan)])
    w = np.lib.stride_tricks.sliding_window_view(pad, window)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        med = np.nanmedian(w, axis=1)
        mad = 1.4826 * np.nanmedian(np.abs(w - med[:, None]), axis=1)
    out = np.isfinite(med) & (np.abs(x - med) > threshold * np.maximum(sigma, mad))
    y = x.copy()
    y[out] = med[out]
    return y, int(out.sum())


def regular(s: Dict[str, np.ndarray], result: Identification,
            max_seconds: float) -> Dict[str, np.ndarray]:
    """Return the samples on the drive's regular grid, and 'dt' [s], the drive's period.

    The fits step the model once per sample period, so a sample that is missing (lost,
    or dropped here for a non-finite value) must not shorten the time between its
    neighbours: its place on the grid is kept and the values there are interpolated
    linearly (a warning counts them). A gap of more than
    MAX_FILL periods splits the run; the longest part is fitted. Positions that wrap at
    +-pi (an angle reported modulo a turn) are unwrapped. Of a recording longer than
    ``max_seconds`` [s], only its most excited stretch is kept (:func:`representative`).
    """
    sel = representative(_in_order(s), result, max_seconds)
    t = sel['t']
    if len(t) < 2:
        return dict(sel, dt=math.nan)
    dt, k = _period(t)
    sel, k = _longest_stretch(sel, k, result)
    return _on_grid(sel, k, dt, result)


def _in_order(s: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """Return the array samples as floats in stamp order, without non-finite or repeated stamps.

    Stamps that often step back (more than 1 % of them) jitter by more than the sample
    period: when each sample was taken is not known, and the data are refused.
    """
    t = np.asarray(s['t'], dtype=float)
    ok = np.isfinite(t)
    back = float(np.mean(np.diff(t[ok]) < 0)) if ok.sum() > 1 else 0.0
    if back > 0.01:  # in arrival order
        raise IdentificationError(
            f'identify: {100 * back:.1f} % of the stamps step back from the one before: they '
            'jitter by more than the sample period, so when each sample was taken is not '
            'known; stamp the samples when the driver reads them, or record a steadier clock')
    sel = {k: np.asarray(v, dtype=float) for k, v in s.items() if np.ndim(v)}
    if not (ok.all() and np.all(np.diff(t) > 0)):  # (a long recording in order: no copy)
        order = np.argsort(t[ok], kind='stable')
        sel = {k: v[ok][order] for k, v in sel.items()}
        t = sel['t']
        keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
        sel = {k: v[keep] for k, v in sel.items()}
    return sel


def _period(t: np.ndarray) -> Tuple[float, np.ndarray]:
    """Return (the drive's period dt [s], each sample's count of periods from the first).

    The period is the slope of the stamps over their sample counts (the median of
    jittering steps is off by many times the slope's error), rounded to whole nanoseconds.
    """
    dts = np.diff(t)
    dt = float(np.median(dts))
    k = np.concatenate([[0.0], np.cumsum(np.maximum(np.round(dts / dt), 1.0))])
    kc = k - k.mean()
    slope = float(np.dot(kc, t - t.mean()) / np.dot(kc, kc))
    if abs(slope / dt - 1.0) < 0.01:
        dt = slope
    dt = round(dt, 9)  # stamps are whole nanoseconds
    return dt, k


def _longest_stretch(sel: Dict[str, np.ndarray], k: np.ndarray, result: Identification
                     ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    """Return (samples, counts) of the longest stretch without a gap over MAX_FILL periods."""
    t = sel['t']
    steps = np.diff(k).astype(np.int64)
    breaks = np.flatnonzero(steps > MAX_FILL)
    if len(breaks):  # the longest stretch without a long gap
        edges = np.concatenate([[0], breaks + 1, [len(t)]])
        j = int(np.argmax(np.diff(edges)))
        a, b = int(edges[j]), int(edges[j + 1])
        result.warnings.append(
            f'the recording has {len(breaks)} gap(s) longer than {MAX_FILL} sample periods; '
            f'the fit uses its longest stretch without one, {t[b - 1] - t[a]:.3g} s of '
            f'{t[-1] - t[0]:.3g} s')
        sel = {name: v[a:b] for name, v in sel.items()}
        k = k[a:b] - k[a]
    return sel, k


def _on_grid(sel: Dict[str, np.ndarray], k: np.ndarray, dt: float,
             result: Identification) -> Dict[str, np.ndarray]:
    """Return the samples interpolated onto every period 0 .. k[-1], and 'dt' [s].

    Samples at counts k; non-finite values are dropped and interpolated over, wrapped
    positions unwrapped (each with a warning). With no sample missing, the arrays are
    returned as they are.
    """
    grid = np.arange(int(k[-1]) + 1, dtype=float)
    whole = len(grid) == len(k)  # no sample missing: the grid is the samples
    out = {'t': sel['t'] if whole else np.interp(grid, k, sel['t'])}
    filled = len(grid) - len(k)
    for name, v in sel.items():
        if name == 't':
            continue
        good = np.isfinite(v)
        if whole and good.all() and not (name == 'position' and wraps(v)):
            out[name] = v
            continue
        if not good.any():
            raise IdentificationError(f'identify: every {name} sample is non-finite (NaN or '
                                      'inf): nothing to identify from')
        filled = max(filled, len(grid) - int(good.sum()))
        if name == 'position':
            if wraps(v):
                v = v.copy()
                v[good] = np.unwrap(v[good])
                result.warnings.append('the positions wrap at +-pi (an angle modulo one turn): '
                                       'unwrapped for the fit; the observer needs the '
                                       'continuous angle (unwrap it in the driver)')
        out[name] = np.interp(grid, k[good], v[good])
    if filled:
        result.warnings.append(f'{filled} of {len(grid)} samples were missing or non-finite: '
                               'filled by interpolation so that every step is one period')
    out['dt'] = dt
    return out


def representative(s: Dict[str, np.ndarray], result: Identification,
                   max_seconds: float) -> Dict[str, np.ndarray]:
    """Return the samples to fit: all of them, or ``max_seconds`` [s] of a longer recording.

    The fits cost time and memory in proportion to the samples, and a minute of a drive's
    motion holds what they need: of a longer recording (samples in stamp order), the
    stretch (tried every quarter of its length) over which the current varies most is
    fitted, and a warning says which. Views, not copies.
    """
    t = s['t']
    if not len(t) or t[-1] - t[0] <= max_seconds:
        return s
    i = np.nan_to_num(s['armature_current'])
    c1, c2 = np.concatenate([[0.0], np.cumsum(i)]), np.concatenate([[0.0], np.cumsum(i * i)])
    step = max_seconds / 4
    starts = np.searchsorted(t, np.append(np.arange(t[0], t[-1] - max_seconds, step),
                                          t[-1] - max_seconds))
    ends = np.searchsorted(t, t[starts] + max_seconds)
    n = np.maximum(ends - starts, 1)
    mean = (c1[ends] - c1[starts]) / n
    j = int(np.argmax((c2[ends] - c2[starts]) / n - mean * mean))
    a, b = int(starts[j]), int(ends[j])
    result.warnings.append(
        f'the recording is {t[-1] - t[0]:.4g} s long: the fit uses the {max_seconds:g} s '
        f'from t = {t[a] - t[0]:.4g} s on (the stretch where the current varies most; the '
        'fits take time in proportion to the samples)')
    return {k: v[a:b] for k, v in s.items()}


def _check_sign(u: np.ndarray, w: np.ndarray, dt: float) -> None:
    """Refuse a current whose sign convention is the reverse of the position's.

    The torque gain is fitted as a positive number, so a reversed current would give an
    absurd motor instead of an error: the acceleration regressed on the torque input,
    the velocity and its sign must rise with the input.
    """
    acc = np.gradient(w, dt)
    X = np.column_stack([u, w, np.sign(w), np.ones_like(u)])
    coef, *_ = np.linalg.lstsq(X, acc, rcond=None)
    r = acc - X @ coef
    cov = np.linalg.pinv(X.T @ X) * float(np.mean(r * r))
    z = coef[0] / math.sqrt(max(cov[0, 0], 1e-300))
    if z < -3:
        raise IdentificationError(
            f'identify: the motor accelerates against its current (the acceleration follows '
            f'{coef[0]:.3g} x the torque input, {abs(z):.0f} stds below 0): the current is '
            'measured with the opposite sign to the position; flip one (io.effort_scale: -1 '
            'with the current in effort) and identify again')


def prepare(s: Dict[str, np.ndarray], kind: str, hold_out: float, result: Identification,
            max_seconds: float) -> Data:
    """Return the samples ``s`` of a ``kind`` motor prepared for the fits (module docstring).

    The last ``hold_out`` of them are held out of the fits (to judge them); the first
    0.5 s of each part (at most a quarter of the fit part) let a predictor settle.
    """
    _require(s, kind)
    sel = regular(s, result, max_seconds)
    t = sel['t']
    N = len(t)
    _check_length(t)
    dt = sel['dt']
    _check_rate(t, dt, result)
    pos = sel['position']
    q, R_theta = _position_noise(pos, result)
    i_gated, sigma_i, field, u = _torque_input(sel, kind, result)
    _excitation(u, i_gated, sigma_i, kind, dt, result)
    # the fits take the samples as regular (period dt): so does the smoothed velocity (the
    # stamps of a driver that stamps when it reads jitter; differencing them would not)
    w = smoothed_velocity(Clock(Limits(sample_period=dt, clock='regular')).times(t), pos)
    if kind != 'series':
        _check_sign(u, w, dt)
    cut = int(round((1.0 - hold_out) * N))
    burn = min(int(round(0.5 / dt)), cut // 4)
    return Data(t=t, y=pos - pos[0], current=i_gated, torque_input=u, field=field,
                voltage=sel.get('armature_voltage'), w_smooth=w, dt=dt, q=q, R_theta=R_theta,
                sigma_i=sigma_i, burn=burn, train=slice(0, cut), test=slice(cut, N))


def _require(s: Dict[str, np.ndarray], kind: str) -> None:
    """Refuse samples without the signals a ``kind`` motor is identified from."""
    for name in ('t', 'position', 'armature_current'):
        if name not in s or len(s[name]) == 0:
            raise IdentificationError(
                f'identify: the data has no {name}; identify needs the position and the '
                'armature current (io.current_source: topic or effort)')
    if kind == 'field' and 'field_current' not in s:
        raise IdentificationError('identify: a field motor needs field_current too')


def _check_length(t: np.ndarray) -> None:
    """Refuse fewer than MIN_SAMPLES samples or MIN_SECONDS [s] of them."""
    N = len(t)
    duration = float(t[-1] - t[0]) if N else 0.0
    if N < MIN_SAMPLES or duration < MIN_SECONDS:
        raise IdentificationError(
            f'identify: {N} samples over {duration:.3g} s is too short; record at least '
            f'{MIN_SECONDS:g} s and {MIN_SAMPLES} samples of motion (back and forth, with '
            'changing current)')


def _check_rate(t: np.ndarray, dt: float, result: Identification) -> None:
    """Warn when over 5 % of the stamps' steps are 25 % off the period dt [s]."""
    dts = np.diff(t)
    irregular = float(np.mean(np.abs(dts - dt) > 0.25 * dt))
    if irregular > 0.05:
        result.warnings.append(f'{100 * irregular:.1f} % of the sample periods differ from the '
                               f'median {dt:.6g} s by more than 25 %: the fit assumes a steady '
                               'rate')


def _position_noise(pos: np.ndarray, result: Identification) -> Tuple[float, float]:
    """Return (the encoder quantum [rad], the position noise variance [rad^2]).

    A quantised position's noise is its quantisation, q^2 / 12; otherwise it is measured
    from the positions' second differences (and q is the quantum of that noise). A
    position that hardly moves is refused.
    """
    q, quantised = encoder_quantum(pos)
    span = float(np.max(pos) - np.min(pos))
    if not span > 0 or (math.isfinite(q) and span < 20 * q):
        raise IdentificationError(
            f'identify: the position hardly changes (range {span:.3g} rad); the motor must '
            'move for its mechanics to be identified: record a run with motion')
    if quantised:
        R_theta = q * q / 12.0
    else:
        # no grid: the position noise from its high-frequency content
        sig = robust_std(np.diff(pos, 2)) / math.sqrt(6.0)
        R_theta = max(sig * sig, 1e-24)
        result.warnings.append('the positions are not on a grid (no quantised encoder); '
                               f'their noise, {math.sqrt(R_theta):.3g} rad, is used instead')
    return (q if quantised else math.sqrt(12 * R_theta)), R_theta


def _torque_input(sel: Dict[str, np.ndarray], kind: str, result: Identification
                  ) -> Tuple[np.ndarray, float, Optional[np.ndarray], np.ndarray]:
    """Return (gated current [A], its noise std [A], gated field current, torque input u(i)).

    u(i) is i (armature), i^2 (series) or iw i (field). A current that never changes
    (a dead sensor) is refused; the current's outliers are gated (:func:`median_gate`).
    """
    i_raw = sel['armature_current']
    if not np.ptp(i_raw) > 0:
        raise IdentificationError(
            f'identify: armature_current reads {i_raw[0]:g} A throughout while the motor '
            'moves: a dead or disconnected current sensor (or the wrong topic) cannot '
            'identify a motor')
    sigma_i = robust_std(np.diff(i_raw, 2)) / math.sqrt(6.0)
    i_gated, n_out = median_gate(i_raw, sigma_i)
    if n_out:
        result.warnings.append(f'{n_out} current outliers (beyond 5 noise stds from the '
                               'median of 7) were replaced by the median')
    result.quality['current_outliers'] = n_out
    field = sel.get('field_current')
    if kind == 'armature':
        u = i_gated
    elif kind == 'series':
        u = i_gated * i_gated
    else:
        field, _ = median_gate(field, robust_std(np.diff(field, 2)) / math.sqrt(6.0))
        u = i_gated * field
    return i_gated, sigma_i, field, u


def _excitation(u: np.ndarray, i_gated: np.ndarray, sigma_i: float, kind: str, dt: float,
                result: Identification) -> None:
    """Warn when the torque input's slow part (what moves the rotor) is hardly above its noise.

    The slow part: below 20 Hz; the noise there: the current noise's share of that band
    (times the series or field motor's sensitivity of u to i).
    """
    b_lp, a_lp = butter(2, min(20.0, 0.4 / dt) * 2 * dt)
    slow = filtfilt(b_lp, a_lp, u)
    passed = max(sigma_i, 1e-12) * math.sqrt(2 * 20.0 * dt) * (
        1 if kind == 'armature' else 2 * float(np.sqrt(np.mean(i_gated ** 2))))
    if np.std(slow) < 3 * passed:
        result.warnings.append('the current hardly changes: the torque gain c = K/J is poorly '
                               'excited (drive the motor back and forth)')
