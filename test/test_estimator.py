"""Estimator: every sample used or skipped with a reason; never a non-finite estimate."""

from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np

from dcmotor_observer.design import ObserverDesign
from dcmotor_observer.estimator import Estimator, Limits, SampleAssembler
from dcmotor_observer.motors import make_observer_model, MotorParameters

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
SERIES = MotorParameters('series', Rt=7.2, Lt=0.917, J=7.046e-4, Bv=0.004, Laf=0.1236)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)


def _est(p=CTMS, **limits):
    m = make_observer_model(p)
    return Estimator(ObserverDesign(m, gains=m.paper_gains), Limits(**limits))


def _sig(n=10, dt=1e-3):
    t = np.arange(n) * dt
    return {'t': t, 'position': 0.01 * t, 'armature_current': np.full(n, 0.5),
            'armature_voltage': np.full(n, 6.0)}


def test_good_samples_all_used():
    r = _est().process(_sig())
    assert list(r.index) == list(range(10)) and not r.skipped


def test_nonfinite_and_absurd_values_are_skipped_by_name():
    s = _sig()
    s['armature_current'][3] = np.nan
    s['armature_voltage'][5] = np.inf
    s['position'][7] = 1e9
    r = _est().process(s)
    assert dict(r.skipped) == {3: 'nonfinite:armature_current',
                               5: 'nonfinite:armature_voltage', 7: 'out_of_range:position'}
    assert list(r.index) == [0, 1, 2, 4, 6, 8, 9]
    assert np.all(np.isfinite(r.states))


def test_duplicate_and_backwards_stamps_skipped_long_jump_back_resets():
    e = _est()
    s = _sig(6)
    s['t'] = np.array([0.0, 0.001, 0.001, 0.0005, 0.002, 0.003])
    r = e.process(s)
    assert dict(r.skipped) == {2: 'duplicate_stamp', 3: 'backwards_stamp'}
    s = _sig(3)
    s['t'] = np.array([0.004, -5.0, -4.999])  # a bag that loops
    r = e.process(s)
    assert (1, 'time_jump_reset') in r.events and list(r.index) == [0, 1, 2]


def test_gap_reinitialises_rather_than_extrapolating():
    e = _est(max_gap=0.1)
    s = _sig(4)
    s['t'] = np.array([0.0, 0.001, 5.0, 5.001])
    s['position'] = np.array([0.0, 0.0, 3.0, 3.0])
    r = e.process(s)
    assert (2, 'gap_reinit') in r.events
    assert r.physical['position'][2] == 3.0  # initialised from the measurement


def test_series_near_zero_current_and_field_near_zero_field_current():
    s = _sig()
    s['armature_current'][4] = 0.0
    s['armature_current'][5] = -1e-5
    r = _est(SERIES).process(s)
    assert dict(r.skipped) == {4: 'near_zero:armature_current',
                               5: 'near_zero:armature_current'}
    s = _sig()
    s['field_current'] = np.full(10, 1.0)
    s['field_voltage'] = np.full(10, 100.0)
    s['field_current'][2] = 0.0
    r = _est(FIELD).process(s)
    assert dict(r.skipped) == {2: 'near_zero:field_current'}


def test_negative_series_current_is_fine():
    s = _sig()
    s['armature_current'][:] = -0.7
    r = _est(SERIES).process(s)
    assert not r.skipped
    assert np.allclose(r.physical['armature_current'][0], -0.7)


def test_counts_accumulate():
    e = _est()
    s = _sig()
    s['position'][1] = np.nan
    e.process(s)
    e.process(s | {'t': s['t'] + 1.0})
    assert e.counts['nonfinite:position'] == 2
    assert e.accepted == 18


def test_assembler_holds_latest_and_reports_missing_or_stale():
    a = SampleAssembler(('position', 'armature_current', 'armature_voltage'), ('position',),
                        stale_timeout=0.5)
    sample, why = a.trigger(0.0, {'position': 1.0}, 0.0)
    assert sample is None and why == 'waiting_for:armature_current'
    a.hold('armature_current', 0.3, 0.0)
    a.hold('armature_voltage', 5.0, 0.0)
    sample, why = a.trigger(0.1, {'position': 1.0}, 0.1)
    assert why is None and sample == {'t': 0.1, 'position': 1.0, 'armature_current': 0.3,
                                      'armature_voltage': 5.0, 'load_torque': 0.0}
    sample, why = a.trigger(1.0, {'position': 1.0}, 1.0)
    assert sample is None and why == 'stale:armature_current'


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-10, 10))


@settings(max_examples=120, deadline=None)
@given(st.sampled_from([CTMS, SERIES, FIELD]), st.integers(1, 25), st.data())
def test_property_fuzzed_samples_never_give_nonfinite_and_lose_nothing(p, n, data):
    e = _est(p)
    t = data.draw(arrays(np.float64, n, elements=st.one_of(
        st.floats(-1, 1), st.floats(allow_nan=True, allow_infinity=True))))
    sig = {'t': t}
    for name in e.required:
        sig[name] = data.draw(arrays(np.float64, n, elements=floats))
    r = e.process(sig)
    assert np.all(np.isfinite(r.states))
    for v in r.physical.values():
        assert np.all(np.isfinite(v))
    # every sample is accounted for exactly once
    assert sorted(list(r.index) + [k for k, _ in r.skipped]) == list(range(n))


def test_a_design_change_applies_to_the_next_initialisation_too():
    from dataclasses import replace
    e = _est()
    e.process(_sig())
    e.set_design(replace(e.design, initial_velocity=5.0))
    e.reset()
    r = e.process(_sig() | {'t': np.arange(10) * 1e-3 + 1.0})
    assert r.physical['velocity'][0] == 5.0


@settings(max_examples=80, deadline=None)
@given(st.sampled_from([CTMS, SERIES, FIELD]), st.integers(1, 25), st.data())
def test_property_single_sample_path_equals_the_batch(p, n, data):
    """process_one (the live node) and process (the replay): same skips, events, estimates."""
    t = np.cumsum(data.draw(arrays(np.float64, n, elements=st.one_of(
        st.floats(-2e-3, 2e-2), st.just(0.0), st.just(0.7), st.just(-1.5)))))
    batch_e, one_e = _est(p), _est(p)
    sig = {'t': t}
    for name in batch_e.required:
        sig[name] = data.draw(arrays(np.float64, n, elements=st.one_of(
            st.floats(-10, 10), st.just(np.nan), st.just(1e9), st.just(0.0))))
    r = batch_e.process(sig)
    ones = [one_e.process_one({k: float(v[i]) for k, v in sig.items()}) for i in range(n)]
    assert [i for i, x in enumerate(ones) if x is not None] == list(r.index)
    assert batch_e.counts == one_e.counts and batch_e.events == one_e.events
    for j, i in enumerate(r.index):
        for k, v in r.physical.items():
            assert np.isclose(ones[i][k], v[j], rtol=1e-9, atol=1e-9), (k, i)


def test_an_overflowing_single_sample_estimate_is_skipped_and_restarted_not_raised():
    # math.exp raises OverflowError where numpy gives inf: the live path must not raise
    e = _est(SERIES)
    s = {'t': 0.0, 'position': 0.0, 'armature_current': 1.0, 'armature_voltage': 1.0}
    assert e.process_one(s) is not None
    e.observer.x = [0.0, 5000.0, 0.0]  # ln|i| estimate far off: exp(...) overflows
    assert e.process_one(dict(s, t=1e-3)) is None
    assert e.counts['nonfinite_estimate'] == 1
    assert e.process_one(dict(s, t=2e-3)) is not None and e.events['init'] == 2
