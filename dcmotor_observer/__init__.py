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

"""Contraction-certified output-injection velocity observers for DC motors.

The pure core (no ROS): models (:mod:`motors`, :mod:`system`), certificates
(:mod:`contraction`), the noise prediction (:mod:`noise`), tuning (:mod:`tuning`), the
design (:mod:`design`), the sampled observer (:mod:`observer`), the per-sample estimator
(:mod:`estimator`), identification (:mod:`identify`), simulation (:mod:`simulation`),
the configuration (:mod:`schema`, :mod:`paramfile`, :mod:`config`), bags (:mod:`bag`).
The ROS 2 shell lives in :mod:`dcmotor_observer.nodes`. The version is package.xml's.
"""

try:
    from importlib.metadata import version as _version
    __version__ = _version('dcmotor_observer')
except Exception:  # not installed (a source checkout on sys.path)
    __version__ = 'unknown'
