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

"""Identification: the motor's data and the observer's noise model from measured samples.

Input: sample arrays (``t`` [s], ``position`` [rad], ``armature_current`` [A], and, if the
drive reports it, ``armature_voltage`` [V]; ``field_current`` for a field motor), as a
bag gives them. Nothing here needs the truth. The steps (docs/identification.md):

1. **Sensors** (:mod:`.data`). The encoder quantum is the spacing of the recorded
   positions; the current noise is estimated from its second differences (robustly: the
   median absolute deviation), and outliers are those far from a running median.
2. **Mechanics, by the prediction-error method** (:mod:`.mechanics`). The model
   theta'' = c u(i) - b theta' - f+ s+(omega) + f- s-(omega) + w, with u(i) = i
   (armature), i^2 (series) or iw it (field), s+/s- the forward/backward parts of a
   smooth sign of the (smoothed) velocity, a load that may step every few seconds and
   white acceleration noise w (a load that changes faster is not in this model: it
   biases c). For given (b, noise intensities) the steady-state Kalman predictor of the
   position (:mod:`.predictor`) is a linear filter, so the innovations are linear in the
   friction and load weights: they are solved by least squares inside a search over the
   rest, which maximises the Gaussian likelihood of the innovations. Unlike least squares
   on the noisy current and a differentiated position, this is not biased by the current
   noise (the predictor filters it) and needs no second derivative of a quantised
   position.
3. **Electrics, by output error** (:mod:`.electrics`, only with a voltage): the current
   equation L i' = u - R i - K omega (armature; series: - K i omega) simulated from the
   measured voltage and the smoothed velocity, fitted to the measured current. It gives
   R, L and the back-EMF constant, hence J = K / c. Without a voltage R and L cannot be
   identified, and J only from a torque constant given in the seed file.
4. **The observer's noise model** (:mod:`.noise`), by the same likelihood on the
   structure it will run (current_filtered with a load state, or full with a load
   state): the random-walk intensities of the motor torque and the unmodelled torque,
   and the current noise.

Fit quality is reported on a held-out last part of the data (the innovations there,
against their predicted size), and the standard deviation of every parameter (from the
least-squares covariance and the likelihood's curvature, :mod:`.stats`) says which are
poorly excited. This module is the entry (:func:`identify`) and the one place that
turns the fits into parameter names; the result types are in :mod:`.result`.
"""

import math
from typing import Dict, Optional, Tuple

import numpy as np

from .data import Data, encoder_quantum, median_gate, prepare, smoothed_velocity
from .electrics import electrics
from .mechanics import mechanics
from .noise import observer_noise
from .predictor import filter_riccati
from .result import Estimate, Identification, IdentificationError
from ..estimation.limits import Limits
from ..estimation.timing import Clock
from ..model.motors import MotorParameters

__all__ = ['Estimate', 'Identification', 'IdentificationError', 'MAX_FIT_SECONDS',
           'encoder_quantum', 'filter_riccati', 'identify', 'median_gate',
           'smoothed_velocity']

MAX_FIT_SECONDS = 60.0  # [s]: a longer recording is fitted on its most excited stretch


def _clock(d: Data, innovations: Optional[np.ndarray], result: Identification) -> str:
    """Return limits.clock for these data: 'stamps', or 'regular' when the stamps jitter.

    The fits take the samples as regular (the period d.dt). A stamp off its regular time
    by delta_k means, if the stamp is when the position was read, a position
    theta(t_reg) + omega delta_k: the position innovations of the regular model then
    follow omega delta_k with slope 1. If the drive sampled on its clock and the stamp
    was taken later (a driver that stamps when it reads), they do not follow it (slope 0).
    The slope, by least squares on the fit part, decides; with stamps steady to within a
    tenth of the position noise it does not matter, and the stamps are kept.
    """
    if innovations is None:
        return 'stamps'
    clock = Clock(Limits(sample_period=d.dt, clock='regular'))
    delta = d.t - clock.times(d.t)
    x = (d.w_smooth * delta)[d.train][d.burn:]
    r = innovations[d.train][d.burn:, 0]
    spread = float(np.sqrt(np.mean(x * x)))
    result.quality['stamp_jitter_std [s]'] = float(np.std(np.diff(d.t)) / math.sqrt(2.0))
    if not spread > 0.1 * math.sqrt(d.R_theta + 1e-300):
        return 'stamps'
    slope = float(np.dot(x, r) / np.dot(x, x))
    result.quality['stamp_slope'] = slope
    if slope < 0.5:
        result.warnings.append(
            f'the stamps jitter ({1e6 * result.quality["stamp_jitter_std [s]"]:.3g} us) but '
            f'the positions follow a steady clock of {d.dt:g} s (slope {slope:.2f}): the '
            'observer steps by whole sample periods (limits.clock: regular)')
        return 'regular'
    return 'stamps'


def _inertia(seed: MotorParameters, c: float, elec: Optional[dict],
             result: Identification) -> Tuple[float, float, str]:
    """Return (J, the torque constant K, where J came from).

    J = K / c: K from the back-EMF constant when the voltage gave it well, else the seed's
    torque constant; without either, the seed's J (and K = c J).
    """
    kind = seed.kind
    torque_const = seed.torque_constant if kind == 'armature' else seed.Laf
    if elec is not None and not elec['K'] > 0:
        result.warnings.append(
            f"the back-EMF constant fitted from the voltage is {elec['K']:.3g} V*s/rad, not "
            'positive: the current equation does not fit the recorded voltage (a voltage that '
            'changes within a sample period, a voltage signal that is not what the drive '
            'applies, or a back-EMF too small against R i to see); R and L may be biased, and '
            "J is taken from the seed's torque constant")
    if elec is not None and elec['rel_std']['K'] < 0.2 and elec['K'] > 0:
        return elec['K'] / c, elec['K'], 'from the back-EMF constant (voltage) and c'
    if torque_const > 0:
        result.not_identified.append('the torque constant: taken from the seed file (J follows '
                                     'from it); the observer depends only on K/J, Bv/J')
        return torque_const / c, torque_const, "from the seed's torque constant and c"
    result.not_identified.append('J: no voltage and no torque constant in the seed, so J is '
                                 "the seed's and K, Bv and the friction are scaled to it; "
                                 'the observer depends only on their ratios')
    return seed.J, c * seed.J, 'kept from the seed (no voltage and no torque constant)'


def _estimates(result: Identification, d: Data, kind: str, fit: dict, J: float,
               J_note: str, elec: Optional[dict]) -> None:
    """Fill ``result.estimates`` (value, std, unit) and warn about poorly excited ones."""
    v, sd = fit['values'], fit['std']
    c = v['c']
    rel_c = sd['c'] / abs(c) if math.isfinite(sd['c']) else math.nan
    est = result.estimates
    est['K/J'] = Estimate(c, sd['c'], '1/(A*s^2)' if kind == 'armature' else 'N*m/(A^2 kg*m^2)')
    est['Bv/J'] = Estimate(v['b'], sd['b'], '1/s')
    est['Fc+/J'] = Estimate(v['f+'], sd['f+'], 'rad/s^2')
    est['Fc-/J'] = Estimate(v['f-'], sd['f-'], 'rad/s^2')
    est['J'] = Estimate(J, J * rel_c if math.isfinite(rel_c) else math.nan, 'kg*m^2', J_note)
    est['encoder quantum'] = Estimate(d.q, math.nan, 'rad')
    est['current noise'] = Estimate(d.sigma_i, math.nan, 'A')
    if elec is not None:
        rel = elec['rel_std']
        est['R'] = Estimate(elec['R'], abs(elec['R']) * rel['R'], 'ohm')
        est['L'] = Estimate(elec['L'], abs(elec['L']) * rel['L'], 'H')
        est['K (back-EMF)'] = Estimate(elec['K'], abs(elec['K']) * rel['K'], 'V*s/rad')
    for name, e in est.items():
        if e.poorly_excited:
            result.warnings.append(f'{name} = {e.value:.4g} +- {e.std:.2g} {e.unit}: poorly '
                                   'excited (std above 20 % of the value)')


def _parameters(result: Identification, d: Data, kind: str, structure: str, fit: dict,
                J: float, K: float, elec: Optional[dict], noise: dict) -> None:
    """Fill ``result.parameters``: the parameter file's values (SI)."""
    v = fit['values']
    p = result.parameters
    p['motor.type'] = kind
    p['motor.torque_constant' if kind == 'armature' else 'motor.mutual_inductance'] = float(K)
    p['motor.inertia'] = float(J)
    p['motor.viscous_friction'] = float(max(v['b'], 0.0) * J)
    p['motor.coulomb_friction_positive'] = float(max(v['f+'], 0.0) * J)
    p['motor.coulomb_friction_negative'] = float(max(v['f-'], 0.0) * J)
    if elec is not None:
        p['motor.armature_resistance'] = float(elec['R'])
        p['motor.armature_inductance'] = float(elec['L'])
    p['sensors.encoder_counts_per_rev'] = int(round(2 * math.pi / d.q)) if d.q > 0 else 0
    p['sensors.typical_current'] = float(max(np.sqrt(np.mean(d.current ** 2)), 1e-3))
    # sensors.typical_armature_voltage is not written: with it the field motor's predicted
    # noise is nearer the truth, but the auto tuner then picks gains whose error is larger
    # (benchmark: 2.46 against 1.41 rad/s; docs/tuning.md)
    p['observer.model'] = structure
    p['observer.estimate_load'] = True
    p['observer.tuning'] = 'auto'
    p['observer.certificate_norm'] = 'lyapunov'
    p['observer.sample_period'] = float(d.dt)
    x = noise['x']
    if structure == 'current_filtered':
        sens = 1.0 if kind == 'armature' else 2 * p['sensors.typical_current']
        p['sensors.current_noise_std'] = float(math.sqrt(x['ru']) / sens)
        p['model_noise.current_rate'] = float(math.sqrt(x['qa']) / (abs(v['c']) * sens))
    else:
        p['sensors.current_noise_std'] = float(d.sigma_i)
        p['model_noise.current_rate'] = 0.0
    p['model_noise.torque_rate'] = float(math.sqrt(x['qt']) * J)
    p['model_noise.torque_noise'] = float(math.sqrt(x['qw']) * J)
    p['sensors.position_noise_std'] = float(math.sqrt(x['rp']))
    if result.quality.get('current_outliers'):
        p['limits.current_outlier_threshold'] = 5.0


def identify(samples: Dict[str, np.ndarray], seed: MotorParameters, structure: str = 'auto',
             hold_out: float = 0.25) -> Identification:
    """Identify a motor and its observer's noise model from samples (module docstring).

    ``seed``: the motor kind, and the values kept where the data cannot tell (J without
    a torque constant or voltage, R and L without a voltage). ``structure``: the observer
    model to fit the noise for: 'current_filtered' (no voltage needed), 'full' (needs the
    voltage and the electrics), or 'auto' (full when the voltage fits, else
    current_filtered).
    """
    if not 0.05 <= hold_out <= 0.5:
        raise IdentificationError(f'--hold-out: {hold_out!r} must be in [0.05, 0.5]')
    kind = seed.kind
    result = Identification()
    d = prepare(samples, kind, hold_out, result, MAX_FIT_SECONDS)
    mech = mechanics(d, result)
    c, b = mech['values']['c'], mech['values']['b']
    if not c > 0:
        raise IdentificationError(
            f'identify: the fitted torque gain c = {c:.3g} is not positive: the current does '
            'not drive the position the way a motor does (sign convention of the current or '
            'the position? a different joint?)')
    elec = electrics(d, kind, result)
    if elec is None:
        result.not_identified.append('R and L: no voltage in the data; the observer models '
                                     'current_filtered and current_fed need neither, and the '
                                     "simulator keeps the seed's")
    if structure == 'auto':  # a field motor's observer is the sensorless full model
        structure = 'full' if elec is not None or kind == 'field' else 'current_filtered'
    noise = observer_noise(d, structure, c, b, result)
    fit = {'values': dict(mech['values']), 'std': dict(mech['std'])}
    J, K, J_note = _inertia(seed, c, elec, result)
    _estimates(result, d, kind, fit, J, J_note, elec)
    _parameters(result, d, kind, structure, fit, J, K, elec, noise)
    result.parameters['limits.clock'] = _clock(d, noise['innovations'], result)
    result.quality['samples'] = float(len(d.t))
    result.quality['duration [s]'] = float(d.t[-1] - d.t[0])
    return result
