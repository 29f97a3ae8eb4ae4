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


"""The verbs and what they run.

:mod:`.cli` (argparse only), record, replay, fleet, identify on a bag; the samples of a
bag (:mod:`.bagsamples`, shared by replay and identify) and the plots. But for the cli,
which dispatches the verbs, no command imports another (the fleet is handed the replay by
the verb). Layer 4.
"""

__all__ = ['bagsamples', 'cli', 'fleet', 'identify_bag', 'plots', 'record', 'replay']
