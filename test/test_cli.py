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

"""The command line, run as a user runs it: python -m dcmotor_observer <verb>."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import config_path, ROOT


def _run(*args, check=True, cwd=ROOT):
    p = subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args], cwd=cwd,
                       capture_output=True, text=True, timeout=600)
    if check:
        assert p.returncode == 0, p.stderr
    assert 'Traceback' not in p.stderr, p.stderr
    return p


def test_tune_json_has_the_documented_keys():
    out = json.loads(_run('tune', config_path('ctms_pm_motor.yaml'), '--json').stdout)
    for key in ('motor', 'A', 'C', 'G', 'error_matrix', 'log_norm', 'gershgorin_bound',
                'proposition2', 'eigenvalues', 'peak_factor', 'contracting',
                'predicted_velocity_noise_std [rad/s]', 'disturbance_bound',
                'certified_velocity_error_bound [rad/s]', 'steady_velocity_error [rad/s]'):
        assert key in out
    A, G, C = (np.array(out[k]) for k in ('A', 'G', 'C'))
    assert np.allclose(np.array(out['error_matrix']), A - G @ C)
    assert out['contracting'] is True and out['motor'] == 'armature'
    assert out['log_norm'] == pytest.approx(-2.0)
    # 1 % of K * 6 A (sensors.typical_current) = 6e-4 N*m; its steady error, under the bound
    assert out['disturbance_torque [N*m]'] == pytest.approx(6e-4)
    assert 0 < out['steady_velocity_error [rad/s]'] <= \
        out['certified_velocity_error_bound [rad/s]']


def test_tune_table_is_readable_and_names_the_shipped_file():
    out = _run('tune', 'series_chiasson_mehta').stdout
    assert 'verdict: contracting in the spectral norm' in out
    assert 'g22 > 0: holds' in out
    assert 'disturbance bound:' in out and 'predicted velocity noise std:' in out


def test_analyze_matrix6_does_not_contract_and_exits_1():
    m6 = '[[-1, 20, 0, 0], [0, -2, 20, 0], [0, 0, -3, 20], [0, 0, 0, -4]]'
    p = _run('analyze', '--matrix', m6, '--json', check=False)
    assert p.returncode == 1
    out = json.loads(p.stdout)
    assert out['contracting'] is False
    assert out['peak_factor'] == pytest.approx(143.65, abs=0.05)
    assert sorted(e[0] for e in out['eigenvalues']) == pytest.approx([-4, -3, -2, -1])


@pytest.mark.parametrize('args,message', [
    (['--matrix', '[[1, 2], [3'], 'not JSON'),
    (['--matrix', '[[1, 2, 3]]'], 'row 1 has 3 entries'),
    (['--matrix', '[[1, 2], [3]]'], 'row 2 has 1 entries; a square matrix of 2 rows'),
    (['--matrix', '[[{"re": 1}, 0], [0, -1]]'], "entry (1, 1) = {'re': 1} must be a finite"),
    (['--matrix', '[]'], 'non-empty list of rows'),
    (['--matrix', '[[-1]]', '--dt', '0'], '--dt: 0.0 must be a finite number > 0'),
    (['--matrix', '[[-1]]', '--dt', '-1'], '--dt: -1.0 must be'),
    (['--matrix', '[[-1]]', '--max-peak', 'nan'], '--max-peak: nan must be'),
    (['--matrix', '[[-1]]', '--max-peak', '0.5'], '--max-peak: 0.5 must be a finite number >= 1'),
    (['--matrix', '[[-1, 0], [0, -1]]', '--norm', 'weighted', '--weights', '[0, 1]'],
     "--weights: '[0, 1]' must be a list of 2 finite numbers > 0"),
    (['--matrix', '[[-1, 0], [0, -1]]', '--norm', 'weighted'], '--weights: the weighted norm'),
])
def test_analyze_bad_input_exits_2_with_the_reason(args, message):
    p = _run('analyze', *args, check=False)
    assert p.returncode == 2 and message in p.stderr, p.stderr


def test_analyze_a_bounded_marginal_matrix_has_a_finite_peak():
    p = _run('analyze', '--matrix', '[[0, 0], [1, -1]]', '--json', check=False)
    assert p.returncode == 1  # log norm > 0: no contraction, but bounded
    assert json.loads(p.stdout)['peak_factor'] == pytest.approx(2 ** 0.5, rel=1e-6)


def test_simulate_writes_csv_and_figures(tmp_path):
    out = tmp_path / 'sim'
    res = json.loads(_run('simulate', config_path('ctms_pm_motor.yaml'), '--duration', '1.0',
                          '--out', str(out), '--json').stdout)
    assert res['max_error_norm_ratio'] <= 1.0 + 1e-6
    header = (out / 'simulation.csv').read_text().splitlines()[0].split(',')
    assert header[:4] == ['t', 'omega', 'omega_hat', 'error_norm_ratio']
    for name in ('velocity.png', 'error_norm.png', 'overview.png', 'state_position.png'):
        png = out / name
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    assert len(res['figures']) >= 5


@pytest.mark.parametrize('args,message', [
    (['--duration', '1e6'], 'more than'), (['--duration', '1', '--dt', '1e-12'], 'more than'),
    (['--duration', '1', '--dt', '0'], '--dt: 0.0 must be'),
    (['--duration', 'inf'], '--duration: inf must be'),
    (['--duration', '1', '--dt', '1e300'], '--dt: 1e+300 s is longer than the run')])
def test_simulate_refuses_absurd_lengths(tmp_path, args, message):
    p = _run('simulate', config_path('ctms_pm_motor.yaml'), '--out', str(tmp_path), *args,
             check=False)
    assert p.returncode == 2 and message in p.stderr, p.stderr


def test_bad_config_exits_2_naming_the_field(tmp_path):
    p = tmp_path / 'bad.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      armature_resistance: -3.0\n')
    r = _run('tune', str(p), check=False)
    assert r.returncode == 2
    assert 'motor.armature_resistance: -3.0 must be >= 0' in r.stderr
    p.write_text('/**:\n  ros__parameters:\n    - 1\n')
    r = _run('tune', str(p), check=False)
    assert r.returncode == 2 and 'ros__parameters must map names to values' in r.stderr


def test_the_entry_points_are_the_verbs_a_user_runs():
    """setup.py's console scripts start in dcmotor_observer.entry (which bounds the BLAS
    threads before numpy loads), each with the function of its name, which starts the
    verb (or node) of that name; importing entry loads no numpy."""
    import re
    import subprocess
    import dcmotor_observer.commands.cli as cli
    import dcmotor_observer.entry as entry
    text = open(f'{ROOT}/setup.py', encoding='utf-8').read()
    scripts = dict(re.findall(r"'(\w+) = dcmotor_observer\.entry:(\w+)'", text))
    assert set(scripts) == {'tune', 'analyze', 'simulate', 'replay', 'record', 'identify',
                            'observer', 'simulator', 'player', 'demo'}
    assert 'dcmotor_observer.commands.cli:' not in text and 'nodes.' not in text
    for name, func in scripts.items():
        assert name == func and entry.ENTRIES[name] is getattr(entry, func)
        if name in ('observer', 'simulator', 'player', 'demo'):
            continue
        assert hasattr(cli, f'{name}_main') and name in cli.parser().format_help()
    probe = ('import sys, dcmotor_observer.entry as e; e.bound_threads(); '
             'print("numpy" in sys.modules, __import__("os").environ["OPENBLAS_NUM_THREADS"])')
    out = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if 'THREADS' not in k},
                         cwd=ROOT).stdout.split()
    assert out == ['False', '1'], out
    # and importing the package, the nodes included, changes neither signals nor env
    probe = ('import os, signal; h = signal.getsignal(signal.SIGINT); '
             'import dcmotor_observer.nodes.observer_node, dcmotor_observer.tools.demo; '
             'print(signal.getsignal(signal.SIGINT) is h, "OPENBLAS_NUM_THREADS" in os.environ,'
             ' "ROS_AUTOMATIC_DISCOVERY_RANGE" in os.environ)')
    env = {k: v for k, v in os.environ.items()
           if 'THREADS' not in k and k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    out = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                         env=env, cwd=ROOT)
    assert out.stdout.split() == ['True', 'False', 'False'], out.stdout + out.stderr


def test_paths_resolve_from_the_callers_folder(tmp_path):
    """A relative --out lands where the user runs the command, not in the repository."""
    _run('simulate', config_path('ctms_pm_motor.yaml'), '--duration', '0.2', '--out', 'rel',
         '--no-plots', cwd=tmp_path)
    assert (tmp_path / 'rel' / 'simulation.csv').exists()


def test_tune_write_stores_gains_that_load_without_tuning(tmp_path):
    """tune --write: the file carries the tuned gains, their metric and fingerprint; it
    loads with those very gains and no tuning; a changed motor value tunes again, saying
    which section changed."""
    from dcmotor_observer.params.config import build, load_config, runs_tuner
    out = tmp_path / 'servo_tuned.yaml'
    p = _run('tune', 'config/small_servo.yaml', '--write', str(out))
    assert 'written' in p.stdout
    fresh = load_config(os.path.join(ROOT, 'config', 'small_servo.yaml'))
    stored = load_config(str(out))
    assert not runs_tuner(stored.values) and runs_tuner(fresh.values)
    assert not [w for w in stored.warnings if 'tuned again' in w], stored.warnings
    assert np.array_equal(stored.design.G, fresh.design.G)
    assert stored.design.certificate().contracting
    changed = build(dict(stored.values, **{'motor.inertia': 1.2 * stored['motor.inertia']}))
    notes = [w for w in changed.warnings if 'tuned again' in w]
    assert notes and 'motor.* values' in notes[0], changed.warnings
    assert not np.array_equal(changed.design.G, stored.design.G)
    p = _run('tune', 'config/small_servo.yaml', '--write', str(tmp_path), check=False)
    assert p.returncode == 2 and 'is a folder' in p.stderr, p.stderr


def test_tune_json_is_strict_json_when_the_gains_do_not_contract(tmp_path):
    """Non-finite numbers (an infinite peak bound) are the strings "inf", "-inf", "nan",
    never the bare Infinity that strict JSON parsers refuse."""
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('/**:\n  ros__parameters:\n    motor:\n      type: armature\n'
                   '    observer:\n      tuning: manual\n      gains: [-5.0, 0.0]\n')
    p = _run('tune', str(cfg), '--json', check=False)
    assert p.returncode == 1, p.stderr

    def refuse(constant):
        raise AssertionError(f'not JSON: {constant}')
    out = json.loads(p.stdout, parse_constant=refuse)
    assert out['contracting'] is False and out['peak_bound'] == 'inf'


def test_every_output_is_checked_before_the_work_starts(tmp_path):
    """A folder given as a file (or a file as a folder, or a place under a file) is refused
    at once, naming the flag: the bag below does not even exist, the --out is reported."""
    a_file = tmp_path / 'taken'
    a_file.write_text('x')
    cases = [
        (('identify', str(tmp_path / 'no.mcap'), '--out', str(tmp_path)), 'is a folder'),
        (('replay', str(tmp_path / 'no.mcap'), '--out', str(a_file)), 'is a file'),
        (('simulate', 'ctms_pm_motor', '--duration', '1', '--out', str(a_file)), 'is a file'),
        (('record', 'small_servo', '--duration', '1', '--out', str(a_file / 'bag')),
         'cannot be created'),
        (('tune', 'small_servo', '--write', str(tmp_path)), 'is a folder'),
    ]
    for args, why in cases:
        p = _run(*args, check=False)
        assert p.returncode == 2, (args, p.stderr)
        flag = '--write' if 'tune' in args else '--out'
        assert f'{flag}: ' in p.stderr and why in p.stderr, (args, p.stderr)
    assert a_file.read_text() == 'x'


def test_fleet_outputs_never_collide():
    from dcmotor_observer.commands.fleet import out_names
    bags = ['a/run', 'b/run', 'c/run_2', 'd/run.mcap', 'e/run_3', 'f/other']
    names = out_names(bags)
    assert len(set(names)) == len(bags), names
    assert names[0] == 'run' and names[2] == 'run_2' and names[4] == 'run_3'
    assert names[5] == 'other' and names[1].startswith('run_') and names[3].startswith('run_')


def test_a_file_that_is_not_mcap_or_is_cut_says_so(tmp_path):
    """Not "a bag with no topics": what the file is, and where it breaks."""
    real = next(os.path.join(ROOT, 'test', 'data', 'ros2_record', f) for f in
                sorted(os.listdir(os.path.join(ROOT, 'test', 'data', 'ros2_record')))
                if f.endswith('.mcap'))
    with open(real, 'rb') as f:
        data = f.read()
    cases = {'text.mcap': (b'not a bag at all\n', 'is not an MCAP file: it starts with'),
             'empty.mcap': (b'', 'is not an MCAP file: it is empty'),
             'cut.mcap': (data[:40], 'is damaged, no topic could be read'),
             'cut3k.mcap': (data[:3000], 'runs past the end of the file')}
    for name, (content, why) in cases.items():
        (tmp_path / name).write_bytes(content)
        for verb, out in (('replay', str(tmp_path / 'o')), ('identify', str(tmp_path / 'i.yaml'))):
            p = _run(verb, str(tmp_path / name), '--out', out, check=False)
            assert p.returncode == 2 and why in p.stderr, (name, verb, p.stderr)
            assert 'needed by this observer' not in p.stderr, p.stderr
