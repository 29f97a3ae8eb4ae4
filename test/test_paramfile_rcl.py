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

"""Parameter files read as ROS reads them: every spelling of a table, against rcl itself.

For each spelling, a file ``p: <spelling>`` is given to rcl (``rclpy.init`` with
``--params-file``, a node that declares what the file holds) and to
:func:`dcmotor_observer.params.paramfile.load_text`; the type and value must agree, or both
refuse the file. The exceptions are lists nested in lists, which rcl's parser reads in
ways of its own (``[[1, 2]]`` as [1, 2], ``[1, [2]]`` as [2]): refused here, with the
reason, rather than copied.
"""

import math

import pytest

from dcmotor_observer.params import paramfile

rclpy = pytest.importorskip('rclpy')

SPELLINGS = [
    '0', '1', '-1', '+1', '10', '0x1f', '0X1F', '010', '-0x10', '007', '1_000',
    '9223372036854775807', '9223372036854775808', '-9223372036854775808',
    '99999999999999999999', '0b101', '0o17', '1.0', '1.', '.5', '-.5', '+.5', '1e3', '1E3',
    '1e-3', '1.0e-03', '-1.5e+10', '1e400', '1e-400', 'inf', '-inf', '+inf', 'Inf', 'INF',
    'nan', 'NaN', 'NAN', '.inf', '-.inf', '.nan', '.NaN', '.Inf', '0.1_0', '1,5', '1.5.',
    '0x1p3', '0x1.8p1', 'infinity', '-Infinity', '1e', 'e3', '12abc', 'true', 'True', 'TRUE',
    'false', 'False', 'FALSE', 'yes', 'Yes', 'YES', 'no', 'No', 'NO', 'on', 'On', 'ON', 'off',
    'Off', 'OFF', 'y', 'Y', 'n', 'N', 'tRue', 'yEs', 'abc', "'abc'", '"abc"', "'1.0'", '"1.0"',
    "'true'", '"10"', 'hello world', "''", '""', '!!str 0.02', '!!str true', '!!float 1',
    '!!int 3', '~', 'null', 'Null', 'NULL', '2001-12-14', '12:30:00', '1:30', 'a: b', "'a: b'",
    '0.5 # comment', '-', '+', '.', '..', '[]', '[1, 2]', '[1.0, 2.0]', '[1, 2.0]',
    '[true, false]', '[a, b]', "['a', 'b']", '[1e-3, 2]', '[yes, no]', '["1", "2"]',
    '[1.0, "x"]', '[[1, 2]]', '[0x10, 1]', '[.5, 1.]', '[inf, nan]', '[~]', '[]  # empty',
    '[ 1 , 2 ]', '\n      - 1\n      - 2', '\n      - 1.0\n      - 2.0',
    '\n      - a\n      - b', '|\n      line', '>\n      folded', '[1.0,\n       2.0]',
    '1e-310', '4.9e-324', '2.2250738585072014e-308', '1e308', '1.7976931348623157e308',
    '1.8e308', '-1e400', '0e500', '0.0e-400', '[[1, 2], [3, 4]]', '[[1.0], [2.0]]', '[[]]',
    '[1, [2]]', '!!str [1]', '!!str', "!!str 'x'", '&a 1.5', '*a', '[1.0, 1e400]',
    '-9223372036854775809', '0x8000000000000000', '!!bool yes', '! 1.5', '*undefined',
    '[&a 1, *a]', '&a [1.5, 2.5]',
]
NESTED = ('[[1, 2]]', '[[]]', '[1, [2]]', '[[1, 2], [3, 4]]', '[[1.0], [2.0]]')


def _file(tmp_path, spelling: str) -> str:
    text = f'/**:\n  ros__parameters:\n    p: {spelling}\n'
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    return text, str(path)


def _rcl(path: str):
    from rclpy.context import Context
    from rclpy.node import Node
    ctx = Context()
    try:
        rclpy.init(args=['--ros-args', '--params-file', path], context=ctx)
    except Exception:  # rcl refuses the file
        return ('refused', None)
    try:
        try:
            node = Node('spelling_probe', context=ctx,
                        automatically_declare_parameters_from_overrides=True)
        except ValueError:  # a parameter without a value (rcl reads [] so)
            return ('none', None)
        p = node.get_parameter('p')
        v = list(p.value) if p.type_.name.endswith('ARRAY') else p.value
        node.destroy_node()
        return (p.type_.name, v)
    finally:
        rclpy.shutdown(context=ctx)


def _ours(text: str):
    try:
        v = paramfile.load_text(text).get('p')
    except ValueError:
        return ('refused', None)
    if v is None or v == []:
        return ('none', None)
    kinds = {bool: 'BOOL', int: 'INTEGER', float: 'DOUBLE', str: 'STRING'}
    if isinstance(v, list):
        return (kinds[type(v[0])] + '_ARRAY', v)
    return (kinds[type(v)], v)


def _same(a, b) -> bool:
    if a[0] != b[0]:
        return False
    x, y = (a[1], b[1]) if isinstance(a[1], list) else ([a[1]], [b[1]])
    return len(x) == len(y) and all(
        (isinstance(p, float) and isinstance(q, float) and math.isnan(p) and math.isnan(q))
        or (p == q and type(p) is type(q)) for p, q in zip(x, y))


def test_every_spelling_is_read_as_rcl_reads_it(tmp_path):
    assert len(SPELLINGS) >= 135
    differ = []
    for spelling in SPELLINGS:
        text, path = _file(tmp_path, spelling)
        rcl, ours = _rcl(path), _ours(text)
        if spelling in NESTED:
            assert ours[0] == 'refused', (spelling, ours)
        elif not _same(rcl, ours):
            differ.append((spelling, rcl, ours))
    assert not differ, differ


def test_a_merge_key_and_an_alias_are_refused_as_rcl_refuses_them():
    text = '/**:\n  ros__parameters:\n    motor:\n      <<: {inertia: 1.5}\n'
    with pytest.raises(ValueError, match='a merge key'):
        paramfile.load_text(text)
    text = '/**:\n  ros__parameters:\n    a: &v 2.5\n    b: *v\n'
    with pytest.raises(ValueError, match='an alias'):
        paramfile.load_text(text)
