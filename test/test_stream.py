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

"""SampleStream, the message path shared by the node and the replay: fuzzed and exact."""

from hypothesis import given, settings, strategies as st
import numpy as np

from conftest import config_path
from dcmotor_observer.estimation.stream import input_topics, TimeBase
from dcmotor_observer.params.config import build, load_config


def _stream(name='ctms_pm_motor.yaml', **changes):
    cfg = load_config(config_path(name))
    if changes:
        cfg = build(dict(cfg.values, **{k.replace('__', '.'): v for k, v in changes.items()}))
    return cfg.stream()


def test_timebase_keeps_nanoseconds_at_epoch_times():
    tb = TimeBase()
    t0 = tb.seconds(1_700_000_000_123_456_789)
    t1 = tb.seconds(1_700_000_000_124_456_790)
    assert round((t1 - t0) * 1e9) == 1_000_001


def test_the_needed_topics_are_written_once_and_never_twice():
    sig = ('armature_current', 'field_current', 'armature_voltage', 'field_voltage')
    trig, held, joint = input_topics(sig, 'topic')
    assert trig == 'armature_current' and 'armature_current' not in held and joint == ()
    trig, held, joint = input_topics(sig, 'effort')
    assert trig == 'joint_states' and joint == ('armature_current',)
    assert held == ('field_current', 'armature_voltage', 'field_voltage', 'load_torque')


def test_field_motor_on_topics_is_triggered_by_the_armature_current():
    s = _stream('field_modelica.yaml', io__current_source='topic')
    assert s.trigger_topic == 'armature_current'
    s.scalar('armature_voltage', 100.0, 0)
    s.scalar('field_voltage', 100.0, 0)
    s.scalar('field_current', 1.0, 0)
    sample = s.scalar('armature_current', 20.0, 1000)
    assert sample['t'] == 1e-6 and sample['field_current'] == 1.0
    assert s.update(sample) is not None


def test_current_from_the_effort_gives_stamped_samples():
    s = _stream('small_servo.yaml', io__current_source='effort', io__effort_scale=2.0)
    assert s.trigger_topic == 'joint_states' and s.held_topics == ('load_torque',)
    sample = s.joint_state(1_700_000_000_000_000_000, ['a', 'motor_joint'], [0.0, 1.5],
                           [7.0, 0.25], 5)
    assert sample['position'] == 1.5 and sample['armature_current'] == 0.5
    assert sample['stamp_ns'] == 1_700_000_000_000_000_000
    assert s.joint_state(1, ['motor_joint'], [0.0], [], 5) is None
    assert s.counts['short_effort_array'] == 1


def test_reconfigure_applies_new_limits_and_the_period_counters_count():
    s = _stream()
    for k in range(5):
        s.scalar('armature_current', 0.1, k)
        s.scalar('armature_voltage', 1.0, k)
        s.update(s.joint_state(k * 10 ** 6 + 1, ['motor_joint'], [0.0], [], k))
    period = s.take_period()
    assert period['accepted'] == 5 and s.take_period() == {}
    cfg = build(dict(load_config(config_path('ctms_pm_motor.yaml')).values,
                     **{'limits.max_abs_position': 0.5}))
    s.reconfigure(**cfg.estimation())
    s.scalar('armature_current', 0.1, 9)
    s.scalar('armature_voltage', 1.0, 9)
    assert s.update(s.joint_state(9 * 10 ** 6, ['motor_joint'], [1.0], [], 9)) is None
    assert s.take_period() == {'out_of_range:position': 1}


names = st.lists(st.sampled_from(['motor_joint', 'other', '']), max_size=3)
values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3))
events = st.lists(st.one_of(
    st.tuples(st.just('js'), st.integers(0, 2 ** 62), names, st.lists(values, max_size=3),
              st.lists(values, max_size=3)),
    st.tuples(st.sampled_from(['armature_current', 'armature_voltage', 'load_torque']),
              values)), max_size=40)


@settings(max_examples=150, deadline=None)
@given(events, st.sampled_from(['ctms_pm_motor.yaml', 'small_servo.yaml']))
def test_property_fuzzed_messages_never_crash_nor_give_nonfinite(evs, name):
    s = _stream(name)
    rx = 10 ** 9
    produced = accepted = 0
    for ev in evs:
        rx += 10 ** 6
        if ev[0] == 'js':
            sample = s.joint_state(ev[1], ev[2], ev[3], ev[4], rx)
        else:
            sample = s.scalar(ev[0], ev[1], rx)
        if sample is not None:
            produced += 1
            phys = s.update(sample)
            if phys is not None:
                accepted += 1
                assert all(np.isfinite(v) for v in phys.values())
    assert accepted + sum(s.estimator.counts.skipped.values()) == produced
