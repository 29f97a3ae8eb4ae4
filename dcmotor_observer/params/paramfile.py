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

"""ROS 2 parameter files <-> flat, checked values (the I/O half of the configuration).

A file in ``config/`` is a ROS 2 parameter file::

    /**:
      ros__parameters:
        motor:
          type: armature
          viscous_friction: 1.0e-3

The nodes get it from rcl (``--params-file``); the CLI, ``replay`` and ``identify``
read it here. To mean the same thing everywhere, scalars are typed as rcl's YAML
parser (rcl_yaml_param_parser, ``get_value``) types them, not as PyYAML would: a
quoted scalar is a string; otherwise true/yes/on... and false/no/off... are booleans,
a scalar that ``strtol`` reads whole (base 0: ``10``, ``0x1f``) is an integer, one
that ``strtod`` reads whole (``1e-3``, ``1.``, ``.5``, ``inf``) is a double, and
anything else a string. So ``1e-3`` is a double here as in a node (PyYAML would say
string). :func:`dump_values` writes floats as both read them (``1.0e-03``).

Checking is as strict as ROS's: a double parameter given as an integer (``1000``) is
refused by ROS when it loads the file, so it is refused here too, with the fix in the
message.
"""

from dataclasses import replace
import difflib
import math
import re
import sys
from typing import Any, Dict, List, Optional, Sequence, Tuple

import yaml

from .joints import check_joint_names, joint_error, split_name
from .schema import ALIASES, ParamSpec, SCHEMA, StringList

# names every node has, which the schema does not describe
ROS_OWN = ('use_sim_time', 'start_type_description_service')
ROS_OWN_PREFIXES = ('qos_overrides.',)

_TRUE = {'Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON'}
_FALSE = {'N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF'}
_SPECIAL_FLOATS = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan}
for _sign, _v in (('', math.inf), ('+', math.inf), ('-', -math.inf)):
    for _w in ('.inf', '.Inf', '.INF'):
        _SPECIAL_FLOATS[_sign + _w] = _v
# strtol with base 0: optional sign, then 0x hex, 0 octal or decimal digits
_STRTOL = re.compile(r'^\s*[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)$')
# strtod (C locale): decimal or hex floats, inf, infinity, nan[(...)]
_STRTOD = re.compile(r'^\s*[+-]?(([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|'
                     r'0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)([pP][+-]?[0-9]+)?|'
                     r'inf|infinity|nan(\([0-9A-Za-z_]*\))?)$', re.IGNORECASE)


def _strtol(t: str) -> int:
    """Return int(t) as C's strtol(t, NULL, 0) reads it: 0x hex, a leading 0 octal."""
    sign = -1 if t[0] == '-' else 1
    digits = t.lstrip('+-')
    if digits[:2] in ('0x', '0X'):
        return sign * int(digits[2:], 16)
    if len(digits) > 1 and digits[0] == '0':
        return sign * int(digits[1:], 8)
    return sign * int(digits, 10)


def rcl_scalar(text: str, quoted: bool) -> Any:
    """Return a YAML scalar typed as rcl's parameter parser types it."""
    if quoted:
        return text
    if text == '':
        return None  # rcl: "No value"; the caller names the parameter
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _STRTOL.match(text):
        v = _strtol(text.strip())
        if -2 ** 63 <= v < 2 ** 63:
            return v  # else strtol's ERANGE: rcl reads it with strtod, as a double
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    if _STRTOD.match(text):
        t = text.strip()
        hexa = re.match(r'^[+-]?0[xX]', t)
        v = float.fromhex(t) if hexa else float(t)
        return text if _out_of_range(t, v, bool(hexa)) else v
    return text


def _out_of_range(t: str, v: float, hexa: bool) -> bool:
    """Return whether strtod reports ERANGE for t (rcl then keeps the text as a string).

    An overflow to inf, or an underflow to a subnormal or zero from digits that are not
    all zero; inf and nan spelt as words are in range.
    """
    if re.search('inf|nan', t, re.IGNORECASE):
        return False
    if math.isinf(v):
        return True
    mantissa = re.split('[pP]' if hexa else '[eE]', t)[0]
    digits = re.sub('^[+-]?0[xX]', '', mantissa) if hexa else mantissa
    return abs(v) < sys.float_info.min and bool(re.search('[1-9a-fA-F]', digits))


class _RclLoader(yaml.SafeLoader):
    """A YAML loader whose plain scalars follow rcl's typing (see :func:`rcl_scalar`).

    An explicit ``!!str`` makes a scalar a string, as in rcl (other tags are ignored,
    as there); aliases (``*name``) and merge keys (``<<``) are refused, as rcl refuses
    them.
    """

    def compose_node(self, parent, index):
        """Compose a node; refuse an alias, as rcl does ("Will not support aliasing")."""
        if self.check_event(yaml.AliasEvent):
            raise yaml.composer.ComposerError(
                None, None, 'an alias (*name) is not read by ROS 2 (rcl refuses the whole '
                'file): write the value out', self.peek_event().start_mark)
        return super().compose_node(parent, index)

    def compose_scalar_node(self, anchor):
        """Compose a scalar; an explicit !!str tag counts as quoting."""
        explicit = self.peek_event().tag == 'tag:yaml.org,2002:str'
        node = super().compose_scalar_node(anchor)
        if explicit:
            if node.value == '':
                raise yaml.constructor.ConstructorError(
                    None, None, 'an empty !!str (rcl refuses it)', node.start_mark)
            node.style = "'"
        return node

    def flatten_mapping(self, node):
        """Refuse YAML merge keys, which rcl's parser does not know."""
        for key, _ in node.value:
            if key.tag == 'tag:yaml.org,2002:merge':
                raise yaml.constructor.ConstructorError(
                    None, None, 'a merge key (<<) is not read by ROS 2 (rcl): write the '
                    'values out', key.start_mark)
        super().flatten_mapping(node)


def _scalar(loader, node):
    if isinstance(node, yaml.SequenceNode):  # !!str on a list: ignored, as rcl does
        return loader.construct_sequence(node, deep=True)
    return rcl_scalar(node.value, node.style in ("'", '"'))


_RclLoader.add_constructor('tag:yaml.org,2002:str', _scalar)
for _tag in ('bool', 'int', 'float', 'null', 'timestamp'):
    _RclLoader.add_constructor(f'tag:yaml.org,2002:{_tag}', _scalar)


def parse(text: str, source: str = 'config') -> Any:
    """Parse a parameter file's YAML text with rcl's scalar typing."""
    try:
        return yaml.load(text, Loader=_RclLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as e:
        raise ValueError(f'config: {source} is not valid YAML: {e}') from e


def _flatten(d: dict, prefix: str, source: str) -> Dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, key + '.', source))
        elif v is None:
            raise ValueError(f'{key}: has no value in {source}')
        else:
            if isinstance(v, list):
                _check_list(key, v, source)
            out[key] = v
    return out


def _check_list(key: str, v: list, source: str) -> None:
    """Refuse what rcl refuses in a list: nested lists, and elements of different types."""
    if any(isinstance(x, (list, dict)) for x in v):
        raise ValueError(f'{key}: {v!r} in {source} nests a list or a mapping in a list; a ROS 2 '
                         'parameter is a flat list of one type (write the values one after '
                         'the other)')
    kinds = {type(x) for x in v}
    if len(kinds) > 1:
        raise ValueError(f'{key}: {v!r} in {source} mixes ' +
                         ', '.join(sorted(k.__name__ for k in kinds)) +
                         ' in one list, which ROS 2 refuses (it would not start the node): '
                         'write every element alike (1.0, not 1, in a list of doubles)')


def section_names(node_name: Optional[str]) -> List[str]:
    """Return the file sections that apply to a node, weakest first, as rcl merges them."""
    names = ['/**']
    if node_name:
        bare = node_name.strip('/').split('/')[-1]
        names += [f'/**/{bare}', bare, '/' + node_name.lstrip('/')]
    return list(dict.fromkeys(names))


def load_text(text: str, node_name: Optional[str] = None,
              source: str = 'config') -> Dict[str, Any]:
    """Return the flat parameters for ``node_name`` from a parameter file's text.

    Sections '/**' (every node) and the node's own ('name', '/name', '/**/name') are
    merged, the more specific winning, as ROS does.
    """
    doc = parse(text, source)
    if not isinstance(doc, dict):
        raise ValueError(f'config: {source} must map node names to {{ros__parameters: '
                         f'...}}, not {type(doc).__name__}')
    merged: Dict[str, Any] = {}
    names = section_names(node_name)
    found = False
    for name in names:
        section = doc.get(name)
        if section is None:
            continue
        if not isinstance(section, dict) or 'ros__parameters' not in section:
            raise ValueError(f'config: {source}: section {name!r} has no ros__parameters')
        body = section['ros__parameters']
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ValueError(f'config: {source}: {name}.ros__parameters must map names to '
                             f'values, not {type(body).__name__}')
        merged.update(_flatten(body, '', source))
        found = True
    if not found:
        raise ValueError(f'config: {source} has no section for {" or ".join(names)}')
    return merged


def load(path: str, node_name: Optional[str] = None) -> Dict[str, Any]:
    """Read a parameter file; return the flat parameters for ``node_name``."""
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except OSError as e:
        raise ValueError(f'config: cannot read {path}: {e.strerror}') from e
    except UnicodeDecodeError as e:
        raise ValueError(f'config: {path} is not UTF-8 text ({e.reason})') from e
    return load_text(text, node_name, path)


# ------------------------------------------------------------------------- checking


def _check_string(spec: ParamSpec, value: Any, bad) -> str:
    """Return a string parameter's value: a string, one of the choices if there are any."""
    if not isinstance(value, str):
        raise bad('must be a string')
    if spec.choices and value not in spec.choices:
        raise bad(f'must be one of {", ".join(spec.choices)}')
    return value


def _check_integer(value: Any, bad) -> None:
    """Refuse what is not an integer (a bool is not one) or does not fit 64 bits."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise bad('must be an integer')
    if not -2 ** 63 <= value < 2 ** 63:
        raise bad('does not fit a 64-bit integer')


def _check_double(spec: ParamSpec, value: Any, bad) -> None:
    """Refuse what ROS would not load as a double (a bool, an integer), or a non-finite one."""
    if isinstance(value, bool) or not isinstance(value, float):
        if isinstance(value, bool):  # YAML's true/yes/on and false/no/off
            raise bad('is a boolean (YAML reads true, yes, on as one); ROS 2 declares '
                      f'{spec.name} as a double: write a number such as 1.0')
        if isinstance(value, int):
            raise bad(f'is an integer; ROS 2 declares {spec.name} as a double: write '
                      f'{float(value)!r}')
        raise bad('must be a floating-point number')
    if not math.isfinite(value):
        raise bad('must be finite')


def _check_double_list(spec: ParamSpec, value: Any, bad) -> list:
    """Return a double array's value as a list: finite doubles only (no integer among them)."""
    if not isinstance(value, (list, tuple)):
        raise bad('must be a list of floating-point numbers')
    for v in value:
        if isinstance(v, bool) or not isinstance(v, float):
            if isinstance(v, int):
                raise bad(f'has an integer {v}; ROS 2 declares {spec.name} as a double '
                          f'array: write {float(v)!r}')
            raise bad('must be a list of floating-point numbers')
        if not math.isfinite(v):
            raise bad('must hold finite numbers only')
    return list(value)


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Return value if it fits spec, else raise ValueError naming field, value and rule."""
    def bad(rule):
        return ValueError(f'{spec.name}: {value!r} {rule}')
    if spec.type is bool:
        if not isinstance(value, bool):
            raise bad('must be true or false')
        return value
    if spec.type is str:
        return _check_string(spec, value, bad)
    if spec.type is StringList:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise bad('must be a list of strings')
        check_joint_names(list(value), spec.name)
        return StringList(value)
    if spec.type is list:
        return _check_double_list(spec, value, bad)
    if spec.type is int:
        _check_integer(value, bad)
    elif spec.type is float:
        _check_double(spec, value, bad)
    lo_ok = value > spec.low if spec.low_open else value >= spec.low
    if not (lo_ok and value <= spec.high):
        raise bad(f'must be {spec.rule()}')
    return value


def is_ros_own(name: str) -> bool:
    """Return whether a name is one ROS gives every node (use_sim_time, qos_overrides.*)."""
    return name in ROS_OWN or name.startswith(ROS_OWN_PREFIXES)


def closest(name: str) -> Optional[str]:
    """Return the schema name closest to a misspelt one, or None."""
    last = name.split('.')[-1]
    same_leaf = [k for k in SCHEMA if k.split('.')[-1] == last]
    if same_leaf:
        return same_leaf[0]
    near = difflib.get_close_matches(name, list(SCHEMA), n=1, cutoff=0.75)
    return near[0] if near else None


def unknown_message(name: str, joints: Sequence[str] = ()) -> str:
    """Return '<name>: unknown parameter; did you mean <closest>?'.

    A joint's setting whose joint is not listed names the closest listed joint.
    """
    head, _, rest = name.partition('.')
    if rest in SCHEMA:
        near = difflib.get_close_matches(head, list(joints), n=1, cutoff=0.6)
        if near:
            return (f'{name}: unknown parameter; {head!r} is not in io.joint_names '
                    f'{list(joints)}: did you mean {near[0]}.{rest}?')
        return (f'{name}: unknown parameter; a setting of joint {head}? list it in '
                'io.joint_names')
    near = closest(name)
    return f'{name}: unknown parameter' + (f'; did you mean {near}?' if near else '')


def validate(params: Dict[str, Any], strict: bool = True) -> Tuple[Dict[str, Any], List[str]]:
    """Return (values, warnings): the defaults overlaid with the checked ``params``.

    An old name (:data:`~dcmotor_observer.params.schema.ALIASES`) sets its new name unless the
    new one is given too, with a warning. An unknown name is an error when ``strict``
    (the CLI), else a warning naming the closest known name (a node, whose parameter
    file may carry other nodes' parameters). With ``io.joint_names``, a name
    ``<joint>.<parameter>`` of a listed joint is checked as that parameter and kept under
    its full name (:mod:`dcmotor_observer.params.joints`); a misplaced one is an error.
    """
    values = {name: spec.default for name, spec in SCHEMA.items()}
    warnings: List[str] = []
    joints = ()
    if 'io.joint_names' in params:
        joints = tuple(check_value(SCHEMA['io.joint_names'], params['io.joint_names']))
    for name, value in params.items():
        if is_ros_own(name):
            continue
        spec = SCHEMA.get(name)
        if spec is None and split_name(name, joints):
            why = joint_error(name, joints)
            if why:
                raise ValueError(why)
            base = split_name(name, joints)[1]
            values[name] = check_value(replace(SCHEMA[base], name=name), value)
            continue
        if spec is None:
            if strict:
                raise ValueError(unknown_message(name, joints))
            warnings.append(unknown_message(name, joints))
            continue
        values[name] = check_value(spec, value)
    for old, new in ALIASES.items():
        if old in params:
            if new in params:
                warnings.append(f'{old} is an old name of {new}, which is also given: '
                                f'{old} is ignored')
            else:
                values[new] = values[old]
                warnings.append(f'{old} is an old name: write {new} (used as {new} = '
                                f'{values[old]!r})')
    return values, warnings


# ------------------------------------------------------------------------- writing


def ros_float(x: float) -> str:
    """Return a float spelt so that rcl and PyYAML both read it as a double (1.0e-03).

    A subnormal (0 < |x| < 2.2e-308) has no such spelling: strtod reports it out of range
    and rcl keeps the text as a string, so it is a ValueError here.
    """
    if x and abs(x) < sys.float_info.min:
        raise ValueError(f'{x!r} is below the smallest normal double ({sys.float_info.min:g}): '
                         'ROS 2 would read it back as a string; write 0.0 or a larger value')
    text = repr(float(x))
    if 'e' in text:
        mant, exp = text.split('e')
        if '.' not in mant:
            mant += '.0'
        if exp[0] not in '+-':
            exp = '+' + exp
        text = f'{mant}e{exp}'
    elif '.' not in text and text not in ('inf', '-inf', 'nan'):
        text += '.0'
    return text


def _yaml_value(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return ros_float(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    return "'" + str(v).replace("'", "''") + "'"


def dump_values(values: Dict[str, Any], section: str = '/**',
                comments: Optional[Dict[str, str]] = None, header: str = '') -> str:
    """Return a ROS 2 parameter file holding ``values`` (flat names), nested by prefix.

    ``comments`` maps a name to a trailing comment. Floats are spelt by
    :func:`ros_float`, strings quoted, so the file reads back to the same values here
    and in rcl.
    """
    comments = comments or {}
    lines = [f'# {ln}' if ln else '#' for ln in header.splitlines()]
    lines += [f'{section}:', '  ros__parameters:']
    tree: Dict[str, Any] = {}
    for name, v in values.items():
        node = tree
        parts = name.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = (name, v)

    def emit(node, depth):
        for key, item in node.items():
            pad = '  ' * depth
            if isinstance(item, dict):
                lines.append(f'{pad}{key}:')
                emit(item, depth + 1)
            else:
                name, v = item
                note = f'  # {comments[name]}' if name in comments else ''
                lines.append(f'{pad}{key}: {_yaml_value(v)}{note}')
    emit(tree, 2)
    return '\n'.join(lines) + '\n'
