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

"""The spacing the certificate cannot cover is said, per file (issue: any spacing "works").

Each step of the sampled observer is the exact exp((A - G C) dt) of the error dynamics, so
the error's own decay is certified at any spacing. Between samples the hold takes the
inputs as straight lines; a transient of the motor's fastest time constant tau bends away
from them, a disturbance the certificate does not bound. Beyond tau / 4 the build, and
so tune, replay and the node, say so.
"""

import glob
import os
import subprocess
import sys

import numpy as np

from conftest import ROOT
from dcmotor_observer.params import paramfile
from dcmotor_observer.params.config import build, load_joints
from dcmotor_observer.sim.simulation import simulate

SERIES = os.path.join(ROOT, 'config', 'series_chiasson_mehta.yaml')


def _series(dt):
    values = paramfile.load(SERIES, None)
    values.update({'observer.sample_period': dt, 'limits.max_gap': max(0.5, 5 * dt)})
    return build(values)


def _said(cfg):
    return [w for w in cfg.warnings if w.startswith('observer.sample_period:')]


def _velocity_rms_error(cfg, dt):
    r = simulate(cfg.design, cfg.scenario(), 3.0, dt, limits=cfg.limits)
    vi = cfg.design.model.velocity_index
    late = r.estimate.t > 0.5
    err = r.true_states[late, vi] - r.estimate.states[late, vi]
    return float(np.sqrt(np.mean(err ** 2)))


def test_a_spacing_beyond_a_quarter_of_the_time_constant_warns_and_costs_what_it_says():
    """Series motor, Lt/Rt = 0.127 s: within 32 ms no warning, and the velocity error stays
    near the one at 1 ms; beyond, a warning that names the limit, and the error grows."""
    spacings = (0.001, 0.02, 0.05, 0.2)
    cfgs = [_series(dt) for dt in spacings]
    assert abs(cfgs[0].design.time_constant[0] - 0.917 / 7.2) < 1e-12
    assert not _said(cfgs[0]) and not _said(cfgs[1])
    for cfg, dt in zip(cfgs[2:], spacings[2:]):
        said = _said(cfg)
        assert said and f'{dt:g} s is longer than 0.0318 s' in said[0], cfg.warnings
        assert 'Lt/Rt = 0.127 s' in said[0]
    fine, within, beyond, slow = (_velocity_rms_error(c, dt) for c, dt in zip(cfgs, spacings))
    assert within < 1.5 * fine and beyond > 2 * fine and slow > 10 * fine
    assert slow > 10 * cfgs[3].prediction.velocity_std


def test_no_shipped_file_is_sampled_beyond_its_gains():
    """Every joint of every file in config/ is sampled within a quarter of its time constant."""
    for path in sorted(glob.glob(os.path.join(ROOT, 'config', '*.yaml'))):
        for joint, cfg in load_joints(path).items():
            period = cfg.limits.sample_period
            assert period <= cfg.design.time_constant[0] / 4, (path, joint)
            assert not _said(cfg), path


def test_tune_says_what_the_certificate_covers_between_samples_and_from_which_spacing(
        tmp_path):
    """tune's sampled-data line names the limit for the file; beyond it, the warning."""
    text = open(SERIES).read().replace('sample_period: 0.001', 'sample_period: 0.2')
    slow = tmp_path / 'slow.yaml'
    slow.write_text(text)
    for path, said in ((SERIES, False), (str(slow), True)):
        r = subprocess.run([sys.executable, '-m', 'dcmotor_observer', 'tune', path],
                           capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert 'Lt/Rt = 0.127 s, 0.0318 s (observer.sample_period = ' in r.stdout
        assert ('warning: observer.sample_period: 0.2 s is longer than 0.0318 s' in r.stdout) \
            == said, r.stdout
