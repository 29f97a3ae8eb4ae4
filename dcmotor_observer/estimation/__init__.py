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


"""From samples to estimates, written once for the live node and the replay.

The estimator, what happens to a sample in order (:mod:`.estimator`); its parts: the
acceptance limits (:mod:`.limits`), the checks and the outlier gate (:mod:`.checks`), the
time policy and the missing samples (:mod:`.timing`), the residual monitor
(:mod:`.monitor`); the assembly of samples from messages (:mod:`.stream`) and the
findings in words (:mod:`.report`). Layer 1: imports :mod:`dcmotor_observer.model`.
"""

__all__ = ['checks', 'estimator', 'limits', 'monitor', 'report', 'stream', 'timing']
