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

"""The benchmark scripts work (quick mode); their numbers are not asserted (no timing tests).

Also the peers' tuning: a pick on the edge of its grid fails, an optimum beyond the first
grid is found by extending it, a score that has stopped changing at an end is accepted.
"""

import math
import os
import re
import subprocess
import sys

import numpy as np
import peers  # benchmarks/ (setup.cfg: pytest's pythonpath)
import pytest

from conftest import ROOT

pytest.importorskip('filterpy')

SCENARIOS = ('servo', 'CTMS, nominal', 'CTMS, load step', 'series, load step',
             'field, sensorless')


def _section(text, start, end):
    i = text.index(start)
    j = text.index(end, i + len(start))
    return text[i:j]


def _table_rows(section):
    return [line for line in section.splitlines()
            if line.startswith('| ') and not line.startswith('| scenario')]


def test_benchmarks_quick_mode_writes_a_full_report(tmp_path):
    out = tmp_path / 'BENCHMARKS.md'
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'benchmarks', 'run.py'), '--quick',
                        '--out', str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text()
    assert '## Accuracy' in text and '## Speed' in text
    # every number of every table is finite; a failed method would show nan
    assert not re.search(r'\b(nan|inf)\b', text, re.IGNORECASE), text
    results = _table_rows(_section(text, '## Accuracy', 'Hyperparameters picked'))
    picks = _table_rows(_section(text, 'Hyperparameters picked', '### Package against'))
    verdict = _table_rows(_section(text, '### Package against', '### Diagnostics'))
    for name in SCENARIOS:
        row = next(line for line in results if line.startswith(f'| {name}'))
        cells = [c.strip() for c in row.strip('|').split('|')]
        # scenario, package, predicted, peak, paper, 6 peers (the ca-kf and motor-kf twice)
        assert len(cells) == 11, row
        scored = [1, 4, 9, 10] if name == 'field, sensorless' else [1, 4, 5, 6, 7, 8, 9, 10]
        assert all(re.fullmatch(r'[-+0-9.e]+ / [-+0-9.e]+', cells[k]) for k in scored), row
        assert all(math.isfinite(float(c)) and float(c) > 0 for c in cells[2:4]), row
        assert any(line.startswith(f'| {name}') for line in verdict)
        tuned = [line for line in picks if line.startswith(f'| {name}')]
        assert any('| motor-kf | q_load' in line for line in tuned), tuned
        assert any('| motor-kf (identified) | q_load' in line for line in tuned), tuned
        # the verdict against every peer and against the peers with the same information
        v = next(line for line in verdict if line.startswith(f'| {name}'))
        assert len([c for c in v.strip('|').split('|')]) == 9, v
        if name != 'field, sensorless':  # no encoder: no fd, fd+lowpass, ca-kf
            assert any('| fd+lowpass | cutoff' in line for line in tuned), tuned
            assert any('| ca-kf | q ' in line for line in tuned), tuned
        else:
            assert cells[5:9] == ['n/a'] * 4, row
    assert 'filterpy / batch' in text
    # the live part ran three processes per node and filled its rows from real runs
    live = text[text.index('## Live node'):]
    for node in ('relay', 'relay, joint_states only', 'observer', 'observer, estimate only',
                 'observer, current in effort'):
        row = next(line for line in live.splitlines() if line.startswith(f'| single | {node} |'))
        assert 'nan' not in row and '/2000 |' in row, row
    # many joints: real node processes, every estimate of every joint counted
    joints = _section(text, '## Many joints in one node', '## Replay speed')
    for name in ('one joint', 'six joints', 'six nodes'):
        row = next(line for line in joints.splitlines() if line.startswith(f'| {name} |'))
        cells = [c.strip() for c in row.strip('|').split('|')]
        assert float(cells[1]) > 0 and cells[3].endswith(' of 3001'), row
    assert re.search(r'Six joints in one node cost [0-9.]+ x one joint', joints)
    # replay speed: the three ways side by side on one bag, the same CSV
    speed = text[text.index('## Replay speed'):]
    assert re.search(r'\| \(c\) / \(a\) \| [0-9.e-]+ \|', speed), speed
    assert '| CSV of (b) and (c) byte-equal | True |' in speed, speed


def test_a_pick_on_the_edge_of_its_grid_fails():
    """A score that keeps improving past every extension is a peer not tuned: refused."""
    with pytest.raises(peers.EdgeError, match='high end of its grid'):
        peers.grid_search(lambda q: 1.0 / q, [peers.LogGrid('q', 1.0, 100.0, 4)],
                          max_extensions=2)
    with pytest.raises(peers.EdgeError, match='b: the pick .* low end'):  # one axis of two
        peers.grid_search(lambda a, b: (math.log10(a) - 1.0) ** 2 + b,
                          [peers.LogGrid('a', 1.0, 100.0, 2), peers.LogGrid('b', 1.0, 10.0, 2)],
                          max_extensions=1)


def test_an_optimum_beyond_the_grid_is_found_by_extending_it():
    pick = peers.grid_search(lambda q: (math.log10(q) - 3.3) ** 2,
                             [peers.LogGrid('q', 1.0, 100.0, 4)])
    assert pick.values['q'] == pytest.approx(10 ** 3.25) and not pick.flat
    grid = pick.grids[0].values()
    assert grid[0] < pick.values['q'] < grid[-1]


def test_a_score_flat_beyond_an_end_is_accepted_and_named():
    """A load noise best at 0: the score levels off below some value; the pick is where."""
    pick = peers.grid_search(lambda q: 1.0 + q, [peers.LogGrid('q', 1e-3, 1.0, 4)])
    assert pick.flat == {'q': 'below'}
    grid = pick.grids[0].values()
    assert grid[0] < 1e-3  # the first grid's end did not show it: it was extended
    assert grid[0] < pick.values['q'] < grid[-1]
    assert pick.score <= 1.001 * (1.0 + grid[0])
    # flat everywhere: no end shows where it levels off, so it is refused
    with pytest.raises(peers.EdgeError, match='does not level off'):
        peers.grid_search(lambda q: 1.0, [peers.LogGrid('q', 1.0, 10.0, 4)], max_extensions=1)


def test_the_peers_follow_a_ramp():
    t = np.arange(0.0, 2.0, 1e-3)
    q = 2 * math.pi / 4096
    position = np.floor(5.0 * t / q) * q  # 5 rad/s through a 4096-count encoder
    late = t > 1.0
    w = peers.constant_acceleration_kf(t, position, q, 1e3)
    assert abs(np.mean(w[late]) - 5.0) < 1e-3
    w = peers.lowpass(peers.finite_difference(t, position), 1e-3, 10.0)
    assert abs(np.mean(w[late]) - 5.0) < 1e-2
