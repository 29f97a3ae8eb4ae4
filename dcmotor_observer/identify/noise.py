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

"""The observer's noise model from the samples, by the innovations' likelihood.

With the mechanics' torque gain c and damping b fixed, the noise intensities of the
structure the observer will run (current_filtered with a load state, or full /
current_fed with a load state) are fitted by the Gaussian likelihood of its
steady-state predictor's innovations (:func:`observer_noise`); for current_filtered the
position's one-step prediction error then decides how far the current is trusted.
"""

import math
from typing import Dict, Optional, Tuple

import numpy as np
from scipy.optimize import minimize

from .data import Data
from .predictor import Predictor
from .result import Identification
from .stats import nll


def observer_noise(d: Data, structure: str, c: float, b: float,
                   result: Identification) -> Dict[str, object]:
    """Fit the noise model of the observer structure by the innovations' likelihood.

    current_filtered: states (theta, omega, a_m, tau), outputs theta and z = c u(i). The
    fitted intensities are exactly the observer's noise model (:func:`dcmotor_observer.
    noise.inputs_for`): white torque noise on omega (model_noise.torque_noise), the random
    walks of a_m (model_noise.current_rate) and of the load tau (model_noise.torque_rate),
    the noise of z (sensors.current_noise_std) and of theta beyond its quantisation
    (sensors.position_noise_std). Otherwise (full, current_fed with a load state):
    states (theta, omega, tau), the measured torque c u(i) a known input, output theta;
    fitted: white acceleration noise, the random walk of tau and the position noise.
    Held out: each output's innovation RMS over its predicted std (about 1 when the model
    fits), in ``quality``. Returns {'x': the intensities by name (qw, qa, qt, ru, rp or
    qw, qt, rp), 'innovations': of the whole data (N x outputs), or None}.
    """
    noise = _NoiseModel(d, structure, c, b)
    best = minimize(noise.objective, noise.x0, method='L-BFGS-B',
                    options={'maxiter': 80, 'eps': 1e-5})
    x = best.x
    if len(noise.outputs) > 1:
        x = _trust_current(noise, x, result)
    r = _held_out_ratios(noise, x, result)
    return {'x': dict(zip(noise.names, 10.0 ** x)), 'innovations': r}


class _NoiseModel:
    """The observer structure's model, its noise at a point x (log10 of the intensities).

    current_filtered: the torque input u(i) measures a_m / c. c and b come from the
    mechanics (fitting them again here, where the load state can take part of c u(i),
    halved K/J on a servo in a velocity loop with a broadband torque: the velocity error
    stayed, the motor data written would have been wrong).
    """

    def __init__(self, d: Data, structure: str, c: float, b: float):
        self.d = d
        self.floor = d.R_theta  # the quantisation: the position noise is never below it
        self.filtered = structure == 'current_filtered'
        if self.filtered:
            self.B = np.zeros((4, 0))
            self.Y = np.column_stack([d.y, d.torque_input])
            self.U = np.zeros((len(d.y), 0))
            u_var = max(d.sigma_i ** 2, 1e-18) if d.field is None else \
                max((d.sigma_i * float(np.mean(np.abs(d.field)))) ** 2, 1e-18)
            self.names = ('qw', 'qa', 'qt', 'ru', 'rp')
            self.A = np.array([[0, 1.0, 0, 0], [0, -b, 1.0, -1.0], [0, 0, 0, 0], [0, 0, 0, 0]])
            self.C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0 / c, 0]])
            self.x0 = np.array([math.log10(c * c * u_var * d.dt),
                                math.log10(c * c * u_var * 10.0), 4.0, math.log10(u_var),
                                math.log10(self.floor)])
            self.outputs = ('position', 'current')
        else:
            self.C = np.array([[1.0, 0, 0]])
            self.A = np.array([[0, 1.0, 0], [0, -b, -1.0], [0, 0, 0]])
            self.B = np.array([[0.0], [1.0], [0.0]])
            self.Y = d.y[:, None]
            self.U = (c * d.torque_input)[:, None]
            self.names = ('qw', 'qt', 'rp')
            self.x0 = np.array([math.log10(max((abs(c) * d.sigma_i) ** 2 * d.dt, 1e-12)), 4.0,
                                math.log10(self.floor)])
            self.outputs = ('position',)

    def parts(self, x: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return (the process noise intensity Qc, the output noise covariance R) of x."""
        floor = self.floor
        if self.filtered:
            qw, qa, qt, ru, rp = 10.0 ** x
            return np.diag([0, qw, qa, qt]), np.diag([floor + rp, ru])
        qw, qt, rp = 10.0 ** x
        return np.diag([0, qw, qt]), np.array([[floor + rp]])

    def innovations(self, x: np.ndarray, part: slice
                    ) -> Tuple[Optional[Predictor], Optional[np.ndarray]]:
        """Return (predictor, innovations on a part) of x; (None, None): not stable."""
        Q, R = self.parts(x)
        pr = Predictor(self.A, self.B, self.C, Q, R, self.d.dt)
        if not pr.rho < 1.0:
            return None, None
        Yf, Uf = pr.filters(self.Y[part], self.U[part])
        r = Yf - (Uf[:, :, 0] if self.U.shape[1] else 0.0)
        return pr, r

    def objective(self, x: np.ndarray) -> float:
        """Return the negative log-likelihood of x on the fit part (1e300: none)."""
        d = self.d
        if np.any(x < -30) or np.any(x > 18):
            return 1e300
        try:
            pr, r = self.innovations(x, d.train)
        except (np.linalg.LinAlgError, ValueError):
            return 1e300
        if pr is None:
            return 1e300
        v = nll(r[d.burn:], pr.S)
        return v if math.isfinite(v) else 1e300

    def position_error(self, z: np.ndarray, part: slice) -> float:
        """Return log(position error power) + log(current innovations' power ratio)^2.

        The ratio: the current innovations' mean square over their predicted variance.
        """
        try:
            pr, r = self.innovations(z, part)
        except (np.linalg.LinAlgError, ValueError):
            return 1e300
        if pr is None:
            return 1e300
        e = r[self.d.burn:]
        ratio = float(np.mean(e[:, 1] ** 2)) / float(pr.S[1, 1])
        return math.log(float(np.mean(e[:, 0] ** 2))) + math.log(ratio) ** 2


def _trust_current(noise: _NoiseModel, x: np.ndarray, result: Identification) -> np.ndarray:
    """Return x, or x refitted by the position's prediction error if that predicts better.

    The position's one-step prediction error decides how far the current is trusted (the
    position noise stays as the likelihood found it); the refit is kept when its held-out
    position innovations are smaller.
    """
    d = noise.d
    fixed = len(x) - 1  # the position noise stays as the likelihood found it
    tail = x[fixed:]
    pem = minimize(lambda xp: noise.position_error(np.concatenate([xp, tail]), d.train),
                   x[:fixed], method='Nelder-Mead',
                   options={'xatol': 1e-3, 'fatol': 1e-6, 'maxfev': 300})
    whole = slice(0, d.test.stop)

    def held(z):
        pr, r = noise.innovations(z, whole)
        return float(np.mean(r[d.test][:, 0] ** 2)) if pr is not None else math.inf
    x_pem = np.concatenate([pem.x, x[fixed:]])
    hp, hm = held(x_pem), held(x)
    result.quality['position_error_ratio_pem_vs_ml_held_out'] = hp / hm
    return x_pem if hp < hm else x


def _held_out_ratios(noise: _NoiseModel, x: np.ndarray,
                     result: Identification) -> Optional[np.ndarray]:
    """Put each output's held-out innovation ratio in ``quality``; return the innovations.

    The predictor runs through the fit part (its state at the start of the held-out part
    is then what a running observer's is), judged on the held-out part only.
    """
    d = noise.d
    r = None
    try:
        pr, r = noise.innovations(x, slice(0, d.test.stop))
        if pr is not None:
            ratio = np.sqrt(np.mean(r[d.test] ** 2, axis=0) / np.diag(pr.S))
            for name, v in zip(noise.outputs, ratio):
                result.quality[f'{name}_innovation_ratio_held_out'] = float(v)
    except (np.linalg.LinAlgError, ValueError):
        pass
    return r
