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


"""The parameters, and the one place that speaks their names.

One catalogue (:mod:`.schema`), parameter files read as rcl reads them
(:mod:`.paramfile`), joints (:mod:`.joints`) and the one build from values to core
objects (:mod:`.config`). Layer 3.
"""

__all__ = ['schema', 'paramfile', 'joints', 'config']
