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


"""Simulation of a motor, its drive and its sensors.

:mod:`.plant` (the true motor with its drive, disturbance and sensors, advanced in
time), :mod:`.simulation` (a scenario's run, with the observer on top; it re-exports
:mod:`.plant`'s names) and the input profiles (:mod:`.profiles`). Layer 2: imports the
model and the estimation.
"""

__all__ = ['plant', 'profiles', 'simulation']
