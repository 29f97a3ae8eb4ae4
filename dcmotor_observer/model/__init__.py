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


"""The maths: motor models, error systems, certificates, noise, tuning, the observer.

The motors: :mod:`.physical` (their data and true plants) and :mod:`.motors` (their
output-injection models, re-exporting the physical names). No I/O and no parameter names
(those are :mod:`dcmotor_observer.params`'s). Layer 0: imports nothing of the package but
:mod:`dcmotor_observer.errors`.
"""

__all__ = ['linalg', 'system', 'physical', 'motors', 'contraction', 'noise', 'observer',
           'design', 'tuning']
