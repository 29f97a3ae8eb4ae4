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

"""ROS parameters <-> the core's schema (:data:`dcmotor_observer.params.schema.SCHEMA`).

Every parameter a node declares (:data:`dcmotor_observer.params.schema.NODES`) gets a
ParameterDescriptor with its description, unit, valid range and whether the node takes
it at runtime, so ``ros2 param describe`` explains it, and a value, so that ``ros2 param
get`` and ``ros2 param dump`` show it: a list that is empty by default is declared with
dynamic typing (ROS types an empty list as a byte array, so a double array could not be
set over it otherwise, nor cleared back to ``[]``). The values read back form the same
flat dict that :func:`dcmotor_observer.params.config.build` takes from a YAML file.

A many-joint node (``io.joint_names``) also declares, for each joint and each parameter a
joint may set for itself (:func:`dcmotor_observer.params.schema.per_joint`), ``<joint>.<name>``
with the joint's value (its own, else the shared one): ``ros2 param get /observer
left_wheel.motor.inertia`` shows what the joint runs with, and a runtime change goes to
one joint. The shared values of those names are then the start-up defaults, read-only.
"""

from typing import Any, Dict, List, Optional

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..params.config import build_joints, Config
from ..params.joints import split_name
from ..params.paramfile import check_value, is_ros_own, unknown_message
from ..params.schema import ALIASES, NodeParams, ParamSpec, per_joint, SCHEMA, StringList


class StartupError(Exception):
    """The parameters cannot start the node; the message says why."""


_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY,
          StringList: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(spec: ParamSpec, runtime: bool, name: str = '',
               note: str = '') -> ParameterDescriptor:
    """Return the ParameterDescriptor of a schema entry (read-only unless ``runtime``).

    ``name``: the declared name when it is not the entry's (``<joint>.<name>``);
    ``note``: why it is read-only, if not the usual restart.
    """
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(
        name=name or spec.name, type=_TYPES[spec.type],
        description=f'{spec.description}{unit}',
        additional_constraints=f'must be {spec.rule()}' + (
            '' if runtime else f'; read-only after start{note}'),
        read_only=not runtime, dynamic_typing=spec.type in (list, StringList))
    if spec.type is float and (spec.low > -float('inf') or spec.high < float('inf')):
        d.floating_point_range = [FloatingPointRange(
            from_value=max(spec.low, -1.7e308), to_value=min(spec.high, 1.7e308), step=0.0)]
    if spec.type is int and spec.low > -float('inf'):
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=2 ** 31 - 1,
                                        step=1)]
    return d


def overrides(node: Node) -> Dict[str, Any]:
    """Return the parameter overrides the node was started with (files, -p), by name.

    rclpy has no public getter for these; ``Node._parameter_overrides`` is the one
    private attribute this package reads, here only: it is how a node can see the names in
    its parameter file that it does not declare (misspelt ones, old ones).
    """
    return {name: p.value for name, p in getattr(node, '_parameter_overrides', {}).items()}


def _declare_one(node: Node, name: str, spec: ParamSpec, default: Any, runtime: bool,
                 given: Dict[str, Any], note: str = '') -> None:
    listed = spec.type in (list, StringList)
    try:
        # a list is declared writable first, so that an empty one can be given its type
        node.declare_parameter(name, default, descriptor(spec, runtime or listed, name, note))
    except (InvalidParameterTypeException, InvalidParameterValueException) as e:
        # a parameter file or -p override that ROS refuses: say it in the schema's words
        value = given.get(name, default)
        kind = 'of the wrong type' if isinstance(e, InvalidParameterTypeException) \
            else 'out of range'
        raise ValueError(f'{name}: {value!r} must be {spec.rule()} ({kind}; '
                         f'ROS: {e})') from e
    if listed:
        _type_empty_list(node, name, spec)
        if not runtime:
            node.set_descriptor(name, descriptor(spec, runtime, name, note))


def _type_empty_list(node: Node, name: str, spec: ParamSpec) -> None:
    """Give an empty list parameter its array type.

    rclpy types a Python [] as a byte array, and rcl reads ``[]`` in a parameter file (as
    ``ros2 param dump`` writes an empty list) as a parameter without a value; either way
    ``ros2 param get`` and ``describe`` would show no list, and a dump would write null.
    """
    p = node.get_parameter(name)
    if p.type_ == Parameter.Type.NOT_SET or (p.type_ == Parameter.Type.BYTE_ARRAY and
                                             not len(p.value)):
        kind = Parameter.Type.STRING_ARRAY if spec.type is StringList \
            else Parameter.Type.DOUBLE_ARRAY
        node.set_parameters([Parameter(name, kind, [])])


def declare(node: Node, node_params: NodeParams) -> None:
    """Declare every schema parameter of the node (see the module docstring).

    Open lower bounds (> 0) are enforced by the core's validation, which names the rule;
    the descriptor's range is the closed interval.
    """
    given = overrides(node)
    joints = ()
    if node_params.declares('io.joint_names') and given.get('io.joint_names'):
        joints = tuple(check_value(SCHEMA['io.joint_names'], list(given['io.joint_names'])))
    for name, spec in SCHEMA.items():
        if not node_params.declares(name) or spec.alias_of:
            continue
        shared = bool(joints) and per_joint(name)
        runtime = node_params.takes_at_runtime(name) and not shared
        note = f' (the shared start value of every joint: set <joint>.{name} to change a ' \
            'joint)' if shared else ''
        _declare_one(node, name, spec, spec.default, runtime, given, note)
    for joint in joints:
        for name, spec in SCHEMA.items():
            if node_params.declares(name) and per_joint(name):
                shared = as_python(node.get_parameter(name))
                _declare_one(node, f'{joint}.{name}', spec,
                             [] if shared is None and spec.type is list else shared,
                             node_params.takes_at_runtime(name), given)


def _value(node: Node, name: str, spec: ParamSpec) -> Any:
    v = as_python(node.get_parameter(name), spec)
    # rcl reads an empty list in a file ('gains: []', as ros2 param dump writes it) as a
    # parameter without a value: for a list that means the empty list
    if v is None and spec.type in (list, StringList):
        return spec.type()
    return v


def values(node: Node, node_params: NodeParams) -> Dict[str, Any]:
    """Return the node's declared schema parameters as a flat dict, plus old names given.

    A many-joint node's values hold ``<joint>.<name>`` for every per-joint name too.
    """
    out: Dict[str, Any] = {}
    for name, spec in SCHEMA.items():
        if node_params.declares(name) and not spec.alias_of:
            out[name] = _value(node, name, spec)
    for joint in (out.get('io.joint_names') or ()):
        for name, spec in SCHEMA.items():
            if node_params.declares(name) and per_joint(name):
                out[f'{joint}.{name}'] = _value(node, f'{joint}.{name}', spec)
    given = overrides(node)
    for old, new in ALIASES.items():
        if old in given:
            out[old] = given[old]
            if new not in given:
                del out[new]  # declared at its default only: the old name's value counts
    return out


def spec_of(name: str, joints) -> Optional[ParamSpec]:
    """Return the schema entry of a declared name (``<joint>.<name>`` too), else None."""
    if name in SCHEMA:
        return SCHEMA[name]
    split = split_name(name, joints)
    return SCHEMA.get(split[1]) if split else None


def as_python(p: Parameter, spec: Optional[ParamSpec] = None) -> Any:
    """Return a parameter's value as the plain Python type the schema checks."""
    v = p.value
    strings = spec is not None and spec.type is StringList
    if p.type_ == Parameter.Type.STRING_ARRAY or (strings and isinstance(v, (list, tuple))):
        return StringList(v)
    if p.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.BYTE_ARRAY,
                   Parameter.Type.INTEGER_ARRAY) or isinstance(v, (list, tuple)):
        return [float(x) if not isinstance(x, bytes) else float(x[0]) for x in (v or [])]
    return v


def unchanged(p: Parameter, values: Dict[str, Any], spec: Optional[ParamSpec] = None) -> bool:
    """Return whether a requested parameter has the value the node already runs with.

    ``ros2 param load`` of a node's own dump sets every parameter, one request each: a
    value that is already in use needs no check, no rebuild and no retune (and a read-only
    one is not being changed).
    """
    if p.name not in values:
        return False
    new, old = as_python(p, spec), values[p.name]
    if isinstance(new, (list, tuple)) or isinstance(old, (list, tuple)):
        return isinstance(new, (list, tuple)) and isinstance(old, (list, tuple)) and \
            list(new) == list(old)
    return type(new) is type(old) and new == old


def unknown_names(node: Node, node_params: NodeParams) -> List[str]:
    """Return a warning per overridden name the schema does not know (with the closest)."""
    joints = node.get_parameter('io.joint_names').value \
        if node.has_parameter('io.joint_names') else ()
    out = []
    for name in overrides(node):
        if spec_of(name, joints or ()) is not None or is_ros_own(name):
            continue
        message = unknown_message(name, joints or ())
        out.append(message.replace('unknown parameter', 'unknown parameter, ignored', 1))
    return out


def load_joints(node: Node, node_params: NodeParams,
                observer: bool = True) -> Dict[str, Config]:
    """Declare the node's parameters and build one Config per joint (StartupError: why).

    Unknown names in the parameter file and old names are logged as warnings.
    """
    try:
        declare(node, node_params)
        configs = build_joints(values(node, node_params), observer=observer, strict=False)
    except ValueError as e:
        raise StartupError(f'bad parameters: {e}') from e
    for w in unknown_names(node, node_params) + [
            w for cfg in configs.values() for w in cfg.warnings if 'unknown parameter' not in w]:
        node.get_logger().warn(w)
    return configs


def load(node: Node, node_params: NodeParams, observer: bool = True) -> Config:
    """Declare the node's parameters and build its one Config (a single-joint node)."""
    configs = load_joints(node, node_params, observer)
    if len(configs) != 1:
        raise StartupError(f'bad parameters: io.joint_names: this node serves one joint, '
                           f'not {len(configs)} ({", ".join(configs)})')
    return next(iter(configs.values()))
