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

"""An observer design: a motor model, its gains, optional load state, and its certificate.

:class:`ObserverDesign` is what a config file describes and what the nodes, the CLI and
the replay tool all build: the output-injection system (with the load augmented when
asked), the gain matrix G, the error matrix A - GC (eq. (3)) and its contraction
certificate.

Gain assembly: G = G_structure(free gains) (eq. (26) / (31) / (41)), plus
``velocity_gain`` added to the velocity row on the first output (the paper's structure
when 0), plus, with load estimation, a last row [load_gain, 0, ...] for the load state
tau = M_Z / J. ``gain_matrix`` given explicitly (manual tuning, or what ``auto``
computes) replaces all of that. G is assembled, and its size checked, when the design
is made: a design that exists is a valid one.
"""

from dataclasses import dataclass, field
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .contraction import balancing_weights, Certificate, certify, disturbance_bound, \
    DisturbanceBound, log_norm, lyapunov_metric, peak_bound_of, transformed
from .motors import ObserverModel
from .observer import Observer
from .system import OutputInjectionSystem
from ..errors import FieldError

MAX_GAIN = 1e15  # [1/s^k]: no sampled observer needs more, and beyond it expm overflows


@dataclass(frozen=True)
class ObserverDesign:
    """A complete observer design; see the module docstring for how G is built.

    norm, weights, max_peak: the norm of the certificate ('spectral', 'weighted' with
    weights, or 'lyapunov' with plain-norm peak bound max_peak). dt [s]: the nominal
    sample period for the discrete check. metric: a transform T (n x n) known to certify
    these gains in the lyapunov norm (found by the tuner, or stored with the gains in a
    parameter file), tried beside the metric search.
    """

    model: ObserverModel
    gains: Sequence[float]
    velocity_gain: float = 0.0
    estimate_load: bool = False
    load_gain: float = 0.0
    gain_matrix: Optional[np.ndarray] = None
    norm: str = 'spectral'
    weights: Optional[Sequence[float]] = None
    max_peak: float = 10.0
    dt: Optional[float] = None
    initial_velocity: float = 0.0
    metric: Optional[np.ndarray] = field(default=None, compare=False)
    _system: OutputInjectionSystem = field(init=False, repr=False, compare=False)
    _G: np.ndarray = field(init=False, repr=False, compare=False)
    _w: Optional[np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        """Assemble G and check the norm weights (a bad size raises, naming the parameter)."""
        s = self.model.system  # built once: the live path reads it every sample
        object.__setattr__(self, '_system', s.with_load_state() if self.estimate_load else s)
        object.__setattr__(self, '_G', self._assemble())
        object.__setattr__(self, '_w', self._checked_weights())

    def _assemble(self) -> np.ndarray:
        s = self.system
        if self.has_gain_matrix:
            G = np.asarray(self.gain_matrix, dtype=float)
            if G.size != s.n * s.m:
                raise FieldError('ObserverDesign.gain_matrix', np.ravel(G).tolist(),
                                 f'has {G.size} values; {s.n} x {s.m} = {s.n * s.m} needed '
                                 f'(row-major, states {", ".join(s.state_names)} by outputs '
                                 f'{", ".join(s.output_names)})')
            G = G.reshape(s.n, s.m).copy()
        else:
            G = self.model.gain_matrix(self.gains)
            G[self.model.velocity_index, 0] += self.velocity_gain
            if self.estimate_load:
                row = np.zeros((1, s.m))
                row[0, 0] = self.load_gain
                G = np.vstack([G, row])
        if not np.all(np.isfinite(G)) or np.max(np.abs(G), initial=0.0) > MAX_GAIN:
            raise FieldError('ObserverDesign.gain_matrix', G.tolist(),
                             f'must be finite and within +-{MAX_GAIN:g} (larger gains are '
                             'time constants far below a picosecond)')
        G.setflags(write=False)
        return G

    def _checked_weights(self) -> Optional[np.ndarray]:
        if self.norm == 'spectral' or (self.norm == 'lyapunov' and not self.weights):
            return None
        n = self.system.n
        w = np.asarray(self.weights if self.weights is not None and len(self.weights) else
                       np.ones(n), dtype=float)
        if w.shape != (n,) or np.any(~np.isfinite(w)) or np.any(w <= 0):
            raise FieldError('ObserverDesign.weights', w.tolist(),
                             f'must be {n} numbers > 0 (one per state: '
                             f'{", ".join(self.system.state_names)})')
        return w

    @property
    def has_gain_matrix(self) -> bool:
        """Return whether an explicit G replaces the structure."""
        return self.gain_matrix is not None and len(np.ravel(self.gain_matrix)) > 0

    @property
    def system(self) -> OutputInjectionSystem:
        """Return the output-injection form (1) it runs on, with the load state if asked."""
        return self._system

    @property
    def G(self) -> np.ndarray:
        """Return the gain matrix (n x m, read-only)."""
        return self._G

    @property
    def error_matrix(self) -> np.ndarray:
        """Return A - G C, eq. (3)."""
        return self.system.error_matrix(self._G)

    @property
    def time_constant(self) -> Tuple[float, str]:
        """Return the fastest time constant [s] of what the observer samples, and its name.

        Models driven by a voltage sample the motor's electrical transients: Lt/Rt (series:
        the sum of both windings'), and Lw/Rw of a field-controlled motor's field winding
        (an armature-controlled one holds its field current). The current-fed models
        sample a current and the rotor: J/Bv (inf without friction). Between samples the
        hold takes outputs and measured currents as straight lines, which a transient
        bends away from by about (dt / tau)^2 / 8 of its size in one sample.
        """
        p = self.model.params
        if self.model.name in ('current_fed', 'current_filtered'):
            return (p.J / p.Bv if p.Bv > 0 else math.inf), 'J/Bv'
        found = [(p.Lt / p.Rt, 'Lt/Rt')]
        if p.kind == 'field':
            found.append((p.Lw / p.Rw, 'Lw/Rw'))
        return min(found)

    def weights_for_system(self) -> Optional[np.ndarray]:
        """Return the norm weights (None: spectral norm, or automatic balancing)."""
        return self._w

    @property
    def hints(self) -> tuple:
        """Return the candidate certificate transforms besides the search ((metric,) or ())."""
        if self.metric is None or self.norm != 'lyapunov':
            return ()
        T = np.asarray(self.metric, dtype=float)
        n = self.system.n
        return (T.reshape(n, n),) if T.size == n * n else ()

    def metric_rate(self) -> float:
        """Return the rate [1/s] the stored metric certifies (-inf: none, or past max_peak).

        The cheap re-check of gains that travel with their certificate: one log norm.
        """
        if not self.hints:
            return -math.inf
        T = self.hints[0]
        M = self.error_matrix
        w = self._w if self._w is not None else balancing_weights(M)
        if not peak_bound_of(T, w) <= self.max_peak:
            return -math.inf
        return -log_norm(transformed(M, T))

    def certificate_transform(self) -> np.ndarray:
        """Return the transform T of the norm that certifies the design (its metric if set)."""
        if self.hints:
            return self.hints[0]
        return np.asarray(self.certificate().transform, dtype=float)

    def rate(self, candidates: int = 16) -> float:
        """Return the certified rate -mu [1/s] in the design's norm (fast, for tuning)."""
        M = self.error_matrix
        if self.norm == 'spectral':
            return -log_norm(M)
        if self.norm == 'weighted':
            return -log_norm(transformed(M, np.diag(self._w)))
        T = lyapunov_metric(M, max_peak=self.max_peak, weights=self._w,
                            candidates=candidates, hints=self.hints)
        return -np.inf if T is None else -log_norm(transformed(M, T))

    def certificate(self) -> Certificate:
        """Return the contraction certificate of A - GC, with the structure's conditions."""
        cert = certify(self.error_matrix, norm=self.norm, weights=self._w,
                       max_peak=self.max_peak, dt=self.dt, hints=self.hints)
        conds = self.conditions()
        failed = [c for c in conds if not c.holds]
        reason = cert.reason
        if not cert.contracting and failed and self.is_paper_structure:
            reason += '; failed: ' + '; '.join(
                f'{c.text} (off by {-c.margin:.6g})' for c in failed)
        if not cert.contracting and self.estimate_load and self.norm != 'lyapunov':
            reason += ('; with load estimation the error matrix has (A - GC)_tau,tau = 0, so '
                       'no diagonal weighting can certify it: use '
                       'observer.certificate_norm: lyapunov')
        return Certificate(**{**cert.__dict__, 'reason': reason,
                              'conditions': [f'{c.text}: {"holds" if c.holds else "fails"}'
                                             f' (margin {c.margin:.6g})' for c in conds]})

    def disturbance(self, cert: Certificate) -> DisturbanceBound:
        """Return the velocity error per N*m of unmodelled torque (see DisturbanceBound).

        The torque enters the plant as the load does: -d/J in the velocity equation, the
        direction Z / J of the observer coordinates. With a load state a constant torque
        is estimated, so ``steady`` is 0; ``step_peak`` is then the peak after a step of
        1 N*m in the load (the load state starts 1/J off).
        """
        s = self.system
        J = self.model.params.J
        c = np.zeros(s.n)
        c[self.model.velocity_index] = 1.0
        b = s.Z[:, 0] / J
        bound = disturbance_bound(self.error_matrix, cert.transform, b, c, cert.rate)
        if self.estimate_load:
            step = np.zeros(s.n)
            step[-1] = 1.0 / J
            peak = disturbance_bound(self.error_matrix, cert.transform, step, c, cert.rate)
            return DisturbanceBound(0.0, bound.certified, peak.step_peak)
        return bound

    @property
    def is_paper_structure(self) -> bool:
        """Return whether G is exactly the paper's structure (no extra gains)."""
        return not self.has_gain_matrix and self.velocity_gain == 0 and not self.estimate_load

    def conditions(self) -> List:
        """Return the paper structure's tuning conditions at the free gains."""
        if self.has_gain_matrix:
            return []
        return self.model.conditions(self.gains)

    def x0_default(self) -> np.ndarray:
        """Return the initial estimate of the unmeasured states (velocity, load)."""
        x0 = np.zeros(self.system.n)
        x0[self.model.velocity_index] = self.initial_velocity
        return x0

    def make_observer(self) -> Observer:
        """Return an :class:`Observer` for this design."""
        return Observer(self.system, self._G, x0_default=self.x0_default(),
                        input_hold=self.model.input_hold)

    def physical(self, S: np.ndarray, sig) -> dict:
        """Map estimates to physical signals; adds ``load_torque`` [N*m] = J tau_hat."""
        return self._load_torque(self.model.physical(S, sig), S[:, -1])

    def physical_one(self, s: Sequence[float], sample: dict) -> dict:
        """Map one estimate (plain floats) to physical signals, as :meth:`physical`."""
        return self._load_torque(self.model.physical_one(s, sample), s[-1])

    def _load_torque(self, out: dict, tau_hat) -> dict:
        """Add load_torque = J tau_hat [N*m] to the physical estimate, if it is estimated."""
        if self.estimate_load:
            out['load_torque'] = self.model.params.J * tau_hat
        return out
