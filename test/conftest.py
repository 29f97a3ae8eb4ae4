"""Shared fixtures: the paper's motors from config/, and ROS isolation for every test.

Every ROS process a test starts keeps DDS discovery on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and uses a domain of its own, so
parallel runs and other machines never see each other's topics.
"""

import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CONFIG = os.path.join(ROOT, 'config')

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(60 + os.getpid() % 40))
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('MPLBACKEND', 'Agg')


def config_path(name: str) -> str:
    """Return the path of a file in config/."""
    return os.path.join(CONFIG, name)


@pytest.fixture
def ctms():
    """Return the CTMS permanent-magnet motor's Config."""
    from dcmotor_observer.config import load_config
    return load_config(config_path('ctms_pm_motor.yaml'))
