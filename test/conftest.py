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

"""Shared fixtures: the paper's motors from config/, and ROS isolation for every test.

Every ROS process a test starts keeps DDS discovery on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and uses a domain of its own, so
parallel runs and other machines never see each other's topics.
"""

import itertools
import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CONFIG = os.path.join(ROOT, 'config')

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('MPLBACKEND', 'Agg')


def config_path(name: str) -> str:
    """Return the path of a file in config/."""
    return os.path.join(CONFIG, name)


_DOMAINS = itertools.count(0, 37)  # 37 is prime to 100: 100 tests before a domain repeats


@pytest.fixture
def ctms():
    """Return the CTMS permanent-magnet motor's Config."""
    from dcmotor_observer.params.config import load_config
    return load_config(config_path('ctms_pm_motor.yaml'))


@pytest.fixture
def ros(request):
    """An rclpy context and executor of this test's own, in a DDS domain of its own."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    # one domain per test (and per pytest process): parallel runs never meet, and tests
    # that follow each other never share one (a process of the last test still shutting
    # down on a loaded machine cannot publish into this one). Domains stay in 1..100:
    # Fast DDS takes ports 7400 + 250 * domain + ..., and above domain 101 they fall into
    # Linux's ephemeral port range, where another socket can hold them.
    os.environ['ROS_DOMAIN_ID'] = str(1 + (os.getpid() + next(_DOMAINS)) % 100)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init()
    ex = SingleThreadedExecutor()
    yield ex
    ex.shutdown()
    rclpy.try_shutdown()
