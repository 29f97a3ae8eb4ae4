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

The layers, each importing only those before it (test_architecture holds it so):

0. :mod:`~dcmotor_observer.model`: motors, error systems, certificates, noise, tuning,
   the sampled observer (the maths; no I/O, no parameter names);
1. :mod:`~dcmotor_observer.estimation`: what happens to a sample (checks, time policy,
   outlier gate, observer step, residual monitor), the assembly of samples from messages,
   the findings in words;
2. :mod:`~dcmotor_observer.sim` (simulation) and :mod:`~dcmotor_observer.identify`
   (identification);
3. :mod:`~dcmotor_observer.params`: the parameter catalogue, parameter files, joints, the
   build from values to core objects;
4. :mod:`~dcmotor_observer.commands`: the verbs (tune, simulate, record, replay,
   identify, fleet);
5. :mod:`~dcmotor_observer.nodes`: the ROS 2 shell;
6. :mod:`~dcmotor_observer.tools`: the demo.

Beside them: :mod:`~dcmotor_observer.io` (MCAP bags and CDR; nothing of the core),
:mod:`~dcmotor_observer.errors` (the error type every layer raises) and
:mod:`~dcmotor_observer.paths` (where config/ is), which import nothing of the package,
and :mod:`~dcmotor_observer.entry`, where every process starts. The version is
package.xml's.
"""


def __getattr__(name: str):
    """Return ``__version__`` when first asked (a metadata lookup: not at every start)."""
    if name != '__version__':
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    try:
        from importlib.metadata import version
        return version('dcmotor_observer')
    except Exception:  # not installed (a source checkout on sys.path)
        return 'unknown'


__all__ = ['__version__', 'commands', 'errors', 'estimation', 'identify', 'io', 'model',
           'nodes', 'params', 'paths', 'sim', 'tools']
