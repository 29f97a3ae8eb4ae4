"""Where the package's data (config/, launch/) is, installed or in a source checkout."""

import os
import sys

PACKAGE = 'dcmotor_observer'


def share_dir() -> str:
    """Return share/dcmotor_observer: the ament index, the Python prefix, or the checkout."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(PACKAGE)
    except Exception:  # not in an ament index (plain venv), or ament_index not installed
        pass
    for base in (sys.prefix, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))):
        for candidate in (os.path.join(base, 'share', PACKAGE), base):
            if os.path.isdir(os.path.join(candidate, 'config')):
                return candidate
    raise FileNotFoundError(f'{PACKAGE}: no share/{PACKAGE}/config found')


def config_file(name: str) -> str:
    """Return the path of a shipped config file (a path that exists is returned as is)."""
    if os.path.exists(name):
        return name
    path = os.path.join(share_dir(), 'config', name if name.endswith('.yaml') else
                        name + '.yaml')
    if not os.path.exists(path):
        raise ValueError(f'config: {name!r} is neither a file nor one of the shipped configs '
                         f'in {os.path.dirname(path)}')
    return path
