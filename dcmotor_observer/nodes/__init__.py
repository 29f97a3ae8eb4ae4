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

"""The ROS 2 shell: nodes that translate messages and parameters into calls of the core.

Importing this package has no side effect. The processes start in
:mod:`dcmotor_observer.entry`, which bounds the BLAS threads before numpy loads and ends
a process quietly on Ctrl-C while it is still starting. Layer 5: the nodes translate
messages and parameters, and call the commands' and the core's functions.
"""

__all__ = ['channel', 'conversions', 'diagnostics', 'observer_node', 'params', 'player_node',
           'runner', 'simulator_node']
