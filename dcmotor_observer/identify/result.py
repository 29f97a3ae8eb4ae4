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

"""What identification returns (:class:`Identification`) and raises.

The fit's stages add their warnings, quality figures and the not-identified to one
:class:`Identification`; :mod:`.fit` fills its estimates and parameters.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, List


class IdentificationError(ValueError):
    """The data cannot identify the motor; the message says why and what to record."""


@dataclass
class Estimate:
    """One identified quantity: value, standard deviation (nan: unknown), unit, note."""

    value: float
    std: float = math.nan
    unit: str = ''
    note: str = ''

    @property
    def poorly_excited(self) -> bool:
        """Return whether the value is not well determined (std above 20 % of it)."""
        return math.isfinite(self.std) and abs(self.std) > 0.2 * abs(self.value)


@dataclass
class Identification:
    """What identify found: estimates by name, the fit quality, warnings, the not-identified.

    ``parameters`` maps a parameter name of the schema (``motor.inertia``, ...) to its
    value, ready for a parameter file; ``estimates`` holds the identified quantities with
    their uncertainty; ``quality`` the held-out fit.
    """

    parameters: Dict[str, object] = field(default_factory=dict)
    estimates: Dict[str, Estimate] = field(default_factory=dict)
    quality: Dict[str, float] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    not_identified: List[str] = field(default_factory=list)
