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

"""The paper's figures as PNG files (matplotlib, headless Agg backend).

For a simulated or replayed run: the velocity and its estimate (Fig. 3, 8,
12), each observer state and its estimate (Fig. 4-5, 9-10, 13-14), and the
error norm over the initial error norm (Fig. 6, 11, 15).
"""

import os
from typing import Dict, List, Optional

import numpy as np


def pyplot():
    """Return matplotlib.pyplot with the headless Agg backend."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: str) -> str:
    """Save a figure as PNG, close it, and return the path."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def series_plot(path: str, t: np.ndarray, lines: Dict[str, np.ndarray], ylabel: str,
                title: str, ref: Optional[float] = None, logy: bool = False) -> str:
    """Plot named lines over t [s] into one PNG; return its path."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for i, (name, y) in enumerate(lines.items()):
        ax.plot(t, y, label=name, lw=1.2 if i == 0 else 1.0, ls='-' if i == 0 else '--')
    if ref is not None:
        ax.axhline(ref, color='k', lw=0.8, ls=':')
    if logy:
        ax.set_yscale('log')
    ax.set_xlabel('t [s]')
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best')
    return save(fig, path)


def run_figures(out_dir: str, table: Dict[str, np.ndarray], state_names: List[str],
                state_units: List[str], motor: str) -> List[str]:
    """Write the paper's figures for a run table (see simulation.SimulationResult.table)."""
    os.makedirs(out_dir, exist_ok=True)
    t = table['t']
    paths = [series_plot(os.path.join(out_dir, 'velocity.png'), t,
                         {'omega (true)': table['omega'], 'omega_hat (estimate)':
                          table['omega_hat']}, 'angular velocity [rad/s]',
                         f'{motor}: angular velocity and its estimate')]
    for name, unit in zip(state_names, state_units):
        if name in table and name + '_hat' in table:
            paths.append(series_plot(os.path.join(out_dir, f'state_{name}.png'), t,
                                     {name: table[name], name + '_hat': table[name + '_hat']},
                                     f'{name} [{unit}]', f'{motor}: {name} and its estimate'))
    if 'error_norm_ratio' in table:
        paths.append(series_plot(os.path.join(out_dir, 'error_norm.png'), t,
                                 {'||e(t)|| / ||e(0)||': table['error_norm_ratio']},
                                 'error norm / initial error norm',
                                 f'{motor}: estimation error norm divided by initial',
                                 ref=1.0))
    paths.append(overview(os.path.join(out_dir, 'overview.png'), table, motor))
    return paths


def overview(path: str, table: Dict[str, np.ndarray], motor: str) -> str:
    """Velocity, its error and the error norm ratio in one figure."""
    plt = pyplot()
    t = table['t']
    rows = 3 if 'error_norm_ratio' in table else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.4 * rows), sharex=True)
    axes[0].plot(t, table['omega'], label='omega (true)')
    axes[0].plot(t, table['omega_hat'], '--', label='omega_hat')
    axes[0].set_ylabel('rad/s')
    axes[0].legend(loc='best')
    axes[0].set_title(f'{motor}: velocity estimate')
    axes[1].plot(t, table['omega_hat'] - table['omega'], color='C3')
    axes[1].set_ylabel('omega_hat - omega\n[rad/s]')
    if rows == 3:
        axes[2].semilogy(t, np.maximum(table['error_norm_ratio'], 1e-12), color='C2')
        axes[2].axhline(1.0, color='k', lw=0.8, ls=':')
        axes[2].set_ylabel('||e|| / ||e(0)||')
    axes[-1].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return save(fig, path)
