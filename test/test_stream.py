"""SampleStream, the message path shared by the node and the replay: fuzzed and exact."""

from hypothesis import given, settings, strategies as st
import numpy as np

from dcmotor_observer.design import ObserverDesign
from dcmotor_observer.estimator import Limits
from dcmotor_observer.motors import make_observer_model, MotorParameters
from dcmotor_observer.stream import SampleStream, TimeBase

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)


def _stream(p=CTMS):
    m = make_observer_model(p)
    return SampleStream(ObserverDesign(m, gains=m.paper_gains), Limits(), 'motor_joint')


def test_timebase_keeps_nanoseconds_at_epoch_times():
    tb = TimeBase()
    t0 = tb.seconds(1_700_000_000_123_456_789)
    t1 = tb.seconds(1_700_000_000_124_456_790)
    assert round((t1 - t0) * 1e9) == 1_000_001


def test_field_motor_is_triggered_by_the_armature_current():
    s = _stream(FIELD)
    assert s.trigger_topic == 'armature_current'
    s.scalar('armature_voltage', 100.0, 0)
    s.scalar('field_voltage', 100.0, 0)
    s.scalar('field_current', 1.0, 0)
    sample = s.scalar('armature_current', 20.0, 1000)
    assert sample['t'] == 1e-6 and sample['field_current'] == 1.0
    assert len(s.process([sample]).index) == 1


names = st.lists(st.sampled_from(['motor_joint', 'other', '']), max_size=3)
values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3))
events = st.lists(st.one_of(
    st.tuples(st.just('js'), st.integers(0, 2 ** 62), names, st.lists(values, max_size=3)),
    st.tuples(st.sampled_from(['armature_current', 'armature_voltage', 'load_torque']),
              values)), max_size=40)


@settings(max_examples=150, deadline=None)
@given(events)
def test_property_fuzzed_messages_never_crash_nor_give_nonfinite(evs):
    s = _stream()
    rx = 10 ** 9
    produced = 0
    outputs = []
    for ev in evs:
        rx += 10 ** 6
        if ev[0] == 'js':
            sample = s.joint_state(ev[1], ev[2], ev[3], rx)
        else:
            sample = s.scalar(ev[0], ev[1], rx)
        if sample is not None:
            produced += 1
            b = s.process([sample])
            outputs.append(b)
    accepted = sum(len(b.index) for b in outputs)
    skipped_samples = sum(len(b.skipped) for b in outputs)
    assert accepted + skipped_samples == produced  # every sample accounted for
    for b in outputs:
        for v in b.physical.values():
            assert np.all(np.isfinite(v))
