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

"""The acceptance limits of samples: what the checks and the time policy compare with."""

from dataclasses import dataclass
import math

from ..errors import FieldError

CLOCKS = ('stamps', 'regular')


@dataclass(frozen=True)
class Limits:
    """Sample acceptance limits (SI units).

    max_abs_position [rad], max_abs_current [A], max_abs_voltage [V], max_abs_load_torque
    [N*m]: larger magnitudes are skipped as absurd. min_abs_current [A]: the series motor
    takes ln|i| and the field-controlled motor divides by iw; samples closer to 0 are
    skipped. max_gap [s]: after a longer silence the estimate is re-initialised.
    backward_reset [s]: a stamp this far behind the last one (a bag that loops) resets the
    estimate; a smaller step back is skipped. stale_timeout [s]: a held signal older than
    this is not used. current_outlier_threshold: in current noise stds (0: no gate).
    sample_period [s]: the nominal spacing of the stamps; longer steps count the samples
    the stamps say are missing (:func:`missing_samples`). clock: 'stamps' steps the
    observer exactly between the stamps; 'regular' takes the drive to sample on a steady
    clock of sample_period whose stamps jitter (a driver that stamps when it reads), so
    each step is the whole number of periods nearest to the stamps' step, at least one
    (:class:`Clock`).
    """

    max_abs_position: float = 1.0e6
    max_abs_current: float = 1.0e4
    max_abs_voltage: float = 1.0e4
    max_abs_load_torque: float = 1.0e5
    min_abs_current: float = 1.0e-3
    max_gap: float = 0.5
    backward_reset: float = 1.0
    stale_timeout: float = 0.5
    current_outlier_threshold: float = 0.0
    sample_period: float = 1.0e-3
    clock: str = 'stamps'

    def __post_init__(self):
        """Check that every limit is a positive finite number (the threshold may be 0)."""
        if self.clock not in CLOCKS:
            raise FieldError('Limits.clock', self.clock, f'is not one of {", ".join(CLOCKS)}')
        for name, value in self.__dict__.items():
            if name == 'clock':
                continue
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
                math.isfinite(value) and (value > 0 or (name == 'current_outlier_threshold'
                                                        and value == 0))
            if not ok:
                raise FieldError(f'Limits.{name}', value, 'must be a finite number > 0')
        if self.sample_period >= self.max_gap:
            raise FieldError('Limits.sample_period', self.sample_period,
                             f'must be below limits.max_gap = {self.max_gap:g} s: with a longer '
                             'period every step is a gap, and the estimate would restart at '
                             'every sample')

    def magnitude_limit(self, signal: str) -> float:
        """Return the largest magnitude accepted for a named signal."""
        if signal == 'position':
            return self.max_abs_position
        if signal.endswith('current'):
            return self.max_abs_current
        if signal.endswith('voltage'):
            return self.max_abs_voltage
        return self.max_abs_load_torque
