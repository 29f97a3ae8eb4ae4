"""ROS parameters <-> the core's config schema (:data:`dcmotor_observer.config.SCHEMA`).

Every schema entry is declared with a ParameterDescriptor carrying its
description, unit, valid range and whether it may change at runtime, so
``ros2 param describe`` explains it. The values read back form the same flat
dict that :func:`dcmotor_observer.config.build` takes from a YAML file.
"""

from typing import Any, Dict, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, \
    ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config import build, Config, ParamSpec, SCHEMA


class StartupError(Exception):
    """The parameters cannot start the node; the message says why."""


_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ParameterDescriptor of a schema entry."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(
        name=spec.name, type=_TYPES[spec.type],
        description=f'{spec.description}{unit}',
        additional_constraints=f'must be {spec.rule()}' + (
            '' if spec.runtime else '; read-only after start'),
        read_only=not spec.runtime)
    if spec.type is float and (spec.low > -float('inf') or spec.high < float('inf')):
        d.floating_point_range = [FloatingPointRange(
            from_value=max(spec.low, -1.7e308), to_value=min(spec.high, 1.7e308), step=0.0)]
    if spec.type is int and spec.low > -float('inf'):
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=2 ** 31 - 1,
                                        step=1)]
    return d


def declare(node: Node, prefixes: Iterable[str]) -> None:
    """Declare every schema parameter whose name starts with one of ``prefixes``.

    Open lower bounds (> 0) are enforced by the core's validation, which
    names the rule; the descriptor's range is the closed interval.
    """
    prefixes = tuple(prefixes)
    for name, spec in SCHEMA.items():
        if not name.startswith(prefixes):
            continue
        try:
            if spec.type is list:
                # an empty list would be typed as a byte array: declare the type only
                node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor(spec))
            else:
                node.declare_parameter(name, spec.default, descriptor(spec))
        except (InvalidParameterTypeException, InvalidParameterValueException) as e:
            # a parameter file or -p override that ROS refuses: say it in the schema's words
            given = node._parameter_overrides.get(name)
            value = given.value if given is not None else spec.default
            kind = 'of the wrong type' if isinstance(e, InvalidParameterTypeException) \
                else 'out of range'
            raise ValueError(f'{name}: {value!r} must be {spec.rule()} ({kind}; '
                             f'ROS: {e})') from e


def values(node: Node, prefixes: Iterable[str]) -> Dict[str, Any]:
    """Return the declared schema parameters as a flat dict (unset lists: their default)."""
    prefixes = tuple(prefixes)
    out: Dict[str, Any] = {}
    for name, spec in SCHEMA.items():
        if not name.startswith(prefixes):
            continue
        try:
            v = node.get_parameter(name).value
        except ParameterUninitializedException:
            v = spec.default
        out[name] = list(v) if spec.type is list else v
    return out


def as_python(p: Parameter) -> Any:
    """Return a parameter's value as the plain Python type the schema checks."""
    v = p.value
    if p.type_ == Parameter.Type.DOUBLE_ARRAY:
        return [float(x) for x in v]
    return v


def load(node: Node, prefixes: Iterable[str], observer: bool = True) -> Config:
    """Declare the node's parameters and build its Config; StartupError names the field."""
    try:
        declare(node, prefixes)
        return build(values(node, prefixes), observer=observer)
    except ValueError as e:
        raise StartupError(f'bad parameters: {e}') from e
