"""The benchmark scripts work (quick mode); their numbers are not asserted (no timing tests)."""

import os
import subprocess
import sys

import pytest

from conftest import ROOT

pytest.importorskip('control')
pytest.importorskip('filterpy')


def test_benchmarks_quick_mode_writes_a_full_report(tmp_path):
    out = tmp_path / 'BENCHMARKS.md'
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'benchmarks', 'run.py'), '--quick',
                        '--out', str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text()
    assert '## Accuracy' in text and '## Speed' in text
    accuracy = text[text.index('## Accuracy'):text.index('Picked on the tuning run')]
    rows = [line for line in accuracy.splitlines() if line.startswith('| armature (CTMS)')]
    assert len(rows) == 2 and all('nan' not in row for row in rows)
    assert all(row.count('certified') == 3 for row in rows)  # paper, auto, auto+load
    assert 'filterpy / batch' in text
    # the live part ran three processes per node and filled its rows from real runs
    live = text[text.index('## Live node'):]
    for node in ('relay', 'observer', 'observer, estimate only'):
        row = next(line for line in live.splitlines() if line.startswith(f'| single | {node} |'))
        assert 'nan' not in row and '/2000 |' in row, row


@pytest.mark.soak
def test_soak_30_minutes_at_1khz():
    seconds = os.environ.get('SOAK_SECONDS', '1800')
    r = subprocess.run([sys.executable, os.path.join(ROOT, 'benchmarks', 'soak.py'),
                        '--duration', seconds], capture_output=True, text=True,
                       timeout=float(seconds) + 300)
    assert r.returncode == 0, r.stderr
    assert 'lost: 0' in r.stdout, r.stdout
