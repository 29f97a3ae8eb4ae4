"""The command line, run as a user runs it: python -m dcmotor_observer <verb>."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import config_path, ROOT


def _run(*args, check=True):
    p = subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_tune_json_has_the_documented_keys():
    out = json.loads(_run('tune', config_path('ctms_pm_motor.yaml'), '--json').stdout)
    for key in ('motor', 'A', 'C', 'G', 'error_matrix', 'log_norm', 'gershgorin_bound',
                'proposition2', 'eigenvalues', 'peak_factor', 'contracting'):
        assert key in out
    A, G, C = (np.array(out[k]) for k in ('A', 'G', 'C'))
    assert np.allclose(np.array(out['error_matrix']), A - G @ C)
    assert out['contracting'] is True and out['motor'] == 'armature'
    assert out['log_norm'] == pytest.approx(-2.0)


def test_tune_table_is_readable():
    out = _run('tune', config_path('series_chiasson_mehta.yaml')).stdout
    assert 'verdict: contracting in the spectral norm' in out
    assert 'g22 > 0: holds' in out


def test_analyze_matrix6():
    m6 = '[[-1, 20, 0, 0], [0, -2, 20, 0], [0, 0, -3, 20], [0, 0, 0, -4]]'
    out = json.loads(_run('analyze', '--matrix', m6, '--json').stdout)
    assert out['contracting'] is False
    assert out['peak_factor'] == pytest.approx(143.65, abs=0.05)
    assert sorted(e[0] for e in out['eigenvalues']) == pytest.approx([-4, -3, -2, -1])


def test_analyze_bad_matrix_exits_2_with_the_reason():
    p = _run('analyze', '--matrix', '[[1, 2], [3', check=False)
    assert p.returncode == 2 and '--matrix' in p.stderr and 'not JSON' in p.stderr
    p = _run('analyze', '--matrix', '[[1, 2, 3]]', check=False)
    assert p.returncode == 2 and 'not a non-empty square matrix' in p.stderr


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


def test_bad_config_exits_2_naming_the_field(tmp_path):
    p = tmp_path / 'bad.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      armature_resistance: -3.0\n')
    r = _run('tune', str(p), check=False)
    assert r.returncode == 2
    assert 'motor.armature_resistance: -3.0 must be >= 0' in r.stderr


def test_console_script_entry_points_exist():
    import dcmotor_observer.cli as cli
    for name in ('tune_main', 'analyze_main', 'simulate_main'):
        assert callable(getattr(cli, name))
    assert os.path.exists(os.path.join(ROOT, 'setup.py'))
