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


"""Identification of a motor's parameters from recorded samples.

:mod:`.fit` is the entry (:func:`.fit.identify`) and turns the fits into parameter
names; its stages: :mod:`.data` (the samples in order, on a regular grid, gated and
checked), :mod:`.mechanics` (the prediction-error fit of the mechanics, with the
steady-state predictor of :mod:`.predictor`), :mod:`.electrics` (the output-error fit of
the current equation), :mod:`.noise` (the observer's noise model); :mod:`.stats` holds
the statistics they share and :mod:`.result` what identification returns and raises.
Layer 2: imports the model and the estimation.
"""

__all__ = ['data', 'electrics', 'fit', 'mechanics', 'noise', 'predictor', 'result', 'stats']
