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

"""Time profiles for the simulator's inputs: voltages [V] and load torque [N*m].

A :class:`Profile` is ``offset + amplitude * shape(t)`` with shape one of
constant (0), step (0 before ``step_time``, 1 after), square (+1/-1 with
period 1/frequency, starting +1 at ``step_time``; 0 before), sine
(sin(2 pi f (t - step_time)) after ``step_time``, 0 before) and smooth_square
(tanh(3 sin(2 pi f (t - step_time))) / tanh(3) after ``step_time``: a back-and-forth
motion with smooth reversals, what a servo's velocity reference often looks like).
"""

from dataclasses import dataclass
import math
from typing import List

import numpy as np

from ..errors import FieldError

PROFILE_KINDS = ('constant', 'step', 'square', 'sine', 'smooth_square')


@dataclass(frozen=True)
class Profile:
    """A scalar input signal of time; units are the signal's (V or N*m)."""

    kind: str = 'constant'
    offset: float = 0.0
    amplitude: float = 0.0
    frequency: float = 1.0
    step_time: float = 0.0

    def __post_init__(self):
        """Check the kind and the numbers."""
        if self.kind not in PROFILE_KINDS:
            raise FieldError('Profile.profile', self.kind,
                             f'is not one of {", ".join(PROFILE_KINDS)}')
        for name in ('offset', 'amplitude', 'frequency', 'step_time'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FieldError(f'Profile.{name}', v, 'must be a finite number')
        if self.kind in ('square', 'sine', 'smooth_square') and self.frequency <= 0:
            raise FieldError('Profile.frequency', self.frequency,
                             f'must be > 0 for a {self.kind} profile')

    def __call__(self, t):
        """Return the value at time(s) t [s]."""
        t = np.asarray(t, dtype=float)
        after = t >= self.step_time
        if self.kind == 'constant':
            shape = np.zeros_like(t)
        elif self.kind == 'step':
            shape = after.astype(float)
        elif self.kind == 'square':
            phase = np.floor(2.0 * self.frequency * (t - self.step_time))
            shape = np.where(after, np.where(phase % 2 == 0, 1.0, -1.0), 0.0)
        elif self.kind == 'sine':
            shape = np.where(after, np.sin(2 * np.pi * self.frequency * (t - self.step_time)),
                             0.0)
        else:
            phase = np.sin(2 * np.pi * self.frequency * (t - self.step_time))
            shape = np.where(after, np.tanh(3.0 * phase) / math.tanh(3.0), 0.0)
        return self.offset + self.amplitude * shape

    def breakpoints(self, t0: float, t1: float) -> List[float]:
        """Return the times in (t0, t1) where the profile jumps."""
        if self.kind in ('constant', 'sine', 'smooth_square') or self.amplitude == 0:
            return [self.step_time] if self.kind in ('sine', 'smooth_square') and \
                t0 < self.step_time < t1 else []
        if self.kind == 'step':
            return [self.step_time] if t0 < self.step_time < t1 else []
        half = 0.5 / self.frequency
        first = max(self.step_time, self.step_time + math.ceil((t0 - self.step_time) / half)
                    * half)
        return [float(x) for x in np.arange(first, t1, half) if t0 < x < t1]
