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

"""Many joints in one node: per-joint parameter sections over shared values.

A robot publishes one sensor_msgs/JointState with every joint. A parameter file for a
node that serves several of them lists the joints and gives each what differs::

    /**:
      ros__parameters:
        io:
          joint_names: [left_wheel, right_wheel]
          current_source: effort
        motor: {inertia: 1.0e-4, ...}        # shared by both
        right_wheel:
          motor: {inertia: 1.1e-4}           # right_wheel.motor.inertia

Each joint's values are the shared values with its own ``<joint>.<name>`` laid over
them, for the names :func:`dcmotor_observer.params.schema.per_joint` allows (motor, sensors,
observer, limits, monitor, the current's source, the simulated drive). A joint's values
are an ordinary single-joint parameter set (``io.joint_name`` = the joint,
``io.joint_names`` empty), so every joint is built, checked and run by the same code as
a single-joint node. No rclpy here.
"""

import re
from typing import Any, Dict, Optional, Sequence, Tuple

from .schema import per_joint, SCHEMA, StringList

JOINT_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
# a joint may not take the name of a parameter section or of ROS's own parameters
RESERVED = frozenset({n.split('.')[0] for n in SCHEMA} | {'qos_overrides', 'use_sim_time',
                                                          'start_type_description_service'})


def check_joint_names(names: Sequence[str], field: str = 'io.joint_names') -> Tuple[str, ...]:
    """Return the joint names, or raise ValueError naming the field, the value and the rule.

    A joint name is also a parameter section (``<joint>.motor.inertia``), so it must be a
    ROS parameter token: letters, digits and _, starting with a letter; listed once; not
    a section name of its own (motor, observer, ...).
    """
    seen = set()
    for name in names:
        if not isinstance(name, str) or not JOINT_NAME.match(name):
            raise ValueError(f'{field}: {name!r} is not a valid joint name: it is also a '
                             'parameter section (<joint>.motor.inertia), so it must be '
                             'letters, digits and _, starting with a letter')
        if name in RESERVED:
            raise ValueError(f'{field}: {name!r} cannot be a joint name: it is a parameter '
                             f'section of its own ({name}.*)')
        if name in seen:
            raise ValueError(f'{field}: {name!r} is listed twice: each joint has one '
                             'observer')
        seen.add(name)
    return tuple(names)


def split_name(name: str, joints: Sequence[str]) -> Optional[Tuple[str, str]]:
    """Return (joint, parameter) for '<joint>.<parameter>' of a listed joint, else None."""
    head, _, rest = name.partition('.')
    if head in joints and rest:
        return head, rest
    return None


def joint_error(name: str, joints: Sequence[str]) -> Optional[str]:
    """Return why '<joint>.<parameter>' is not a per-joint parameter (None: it is one)."""
    split = split_name(name, joints)
    if split is None:
        return None
    joint, base = split
    if base not in SCHEMA:
        return f'{name}: unknown parameter of joint {joint} ({base} is not a parameter)'
    if not per_joint(base):
        return (f'{name}: {base} cannot differ between joints (it is one for the node); '
                f'set {base} once')
    return None


def joints_of(values: Dict[str, Any]) -> Tuple[str, ...]:
    """Return the joints a node serves: io.joint_names, else (io.joint_name,)."""
    names = values.get('io.joint_names') or ()
    return tuple(names) if names else (values['io.joint_name'],)


def is_multi(values: Dict[str, Any]) -> bool:
    """Return whether the values describe a many-joint node (io.joint_names not empty)."""
    return bool(values.get('io.joint_names'))


def joint_values(values: Dict[str, Any], joint: str) -> Dict[str, Any]:
    """Return one joint's single-joint values: the shared ones, its own laid over them."""
    # old names are already applied to their new ones: the joint's values hold only these
    out = {name: v for name, v in values.items() if name in SCHEMA and not SCHEMA[name].alias_of}
    if is_multi(values):
        prefix = joint + '.'
        for name, v in values.items():
            if name.startswith(prefix):
                out[name[len(prefix):]] = v
        out['io.joint_names'] = StringList()
    out['io.joint_name'] = joint
    return out
