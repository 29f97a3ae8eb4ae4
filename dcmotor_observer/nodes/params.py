"""ROS parameters <-> the core's schema (:data:`dcmotor_observer.schema.SCHEMA`).

Every parameter a node declares (:data:`dcmotor_observer.schema.NODES`) gets a
ParameterDescriptor with its description, unit, valid range and whether the node takes
it at runtime, so ``ros2 param describe`` explains it, and a value, so that ``ros2 param
get`` and ``ros2 param dump`` show it: a list that is empty by default is declared with
dynamic typing (ROS types an empty list as a byte array, so a double array could not be
set over it otherwise, nor cleared back to ``[]``). The values read back form the same
flat dict that :func:`dcmotor_observer.config.build` takes from a YAML file.
"""

from typing import Any, Dict, List

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config import build, Config
from ..paramfile import closest, is_ros_own
from ..schema import ALIASES, NodeParams, ParamSpec, SCHEMA


class StartupError(Exception):
    """The parameters cannot start the node; the message says why."""


_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(spec: ParamSpec, runtime: bool) -> ParameterDescriptor:
    """Return the ParameterDescriptor of a schema entry (read-only unless ``runtime``)."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(
        name=spec.name, type=_TYPES[spec.type],
        description=f'{spec.description}{unit}',
        additional_constraints=f'must be {spec.rule()}' + (
            '' if runtime else '; read-only after start'),
        read_only=not runtime, dynamic_typing=spec.type is list)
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


def declare(node: Node, node_params: NodeParams) -> None:
    """Declare every schema parameter of the node (see the module docstring).

    Open lower bounds (> 0) are enforced by the core's validation, which names the rule;
    the descriptor's range is the closed interval.
    """
    given = overrides(node)
    for name, spec in SCHEMA.items():
        if not node_params.declares(name) or spec.alias_of:
            continue
        try:
            node.declare_parameter(name, spec.default,
                                   descriptor(spec, node_params.takes_at_runtime(name)))
        except (InvalidParameterTypeException, InvalidParameterValueException) as e:
            # a parameter file or -p override that ROS refuses: say it in the schema's words
            value = given.get(name, spec.default)
            kind = 'of the wrong type' if isinstance(e, InvalidParameterTypeException) \
                else 'out of range'
            raise ValueError(f'{name}: {value!r} must be {spec.rule()} ({kind}; '
                             f'ROS: {e})') from e


def values(node: Node, node_params: NodeParams) -> Dict[str, Any]:
    """Return the node's declared schema parameters as a flat dict, plus old names given."""
    out: Dict[str, Any] = {}
    for name, spec in SCHEMA.items():
        if node_params.declares(name) and not spec.alias_of:
            v = as_python(node.get_parameter(name))
            # rcl reads an empty list in a file ('gains: []', as ros2 param dump writes
            # it) as a parameter without a value: for a list that means the empty list
            out[name] = [] if v is None and spec.type is list else v
    given = overrides(node)
    for old, new in ALIASES.items():
        if old in given:
            out[old] = given[old]
            if new not in given:
                del out[new]  # declared at its default only: the old name's value counts
    return out


def as_python(p: Parameter) -> Any:
    """Return a parameter's value as the plain Python type the schema checks."""
    v = p.value
    if p.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.BYTE_ARRAY,
                   Parameter.Type.INTEGER_ARRAY) or isinstance(v, (list, tuple)):
        return [float(x) if not isinstance(x, bytes) else float(x[0]) for x in (v or [])]
    return v


def unknown_names(node: Node, node_params: NodeParams) -> List[str]:
    """Return a warning per overridden name the schema does not know (with the closest)."""
    out = []
    for name in overrides(node):
        if name in SCHEMA or is_ros_own(name):
            continue
        near = closest(name)
        out.append(f'{name}: unknown parameter, ignored' +
                   (f'; did you mean {near}?' if near else ''))
    return out


def load(node: Node, node_params: NodeParams, observer: bool = True) -> Config:
    """Declare the node's parameters and build its Config; StartupError names the field.

    Unknown names in the parameter file and old names are logged as warnings.
    """
    try:
        declare(node, node_params)
        cfg = build(values(node, node_params), observer=observer, strict=False)
    except ValueError as e:
        raise StartupError(f'bad parameters: {e}') from e
    for w in unknown_names(node, node_params) + [w for w in cfg.warnings
                                                 if 'unknown parameter' not in w]:
        node.get_logger().warn(w)
    return cfg
