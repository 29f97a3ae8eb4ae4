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

"""Estimator: the one per-sample definition, its vectorisation, the gate and the monitor."""

from dataclasses import replace

from hypothesis import given, HealthCheck, settings, strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
import pytest

from conftest import config_path
from dcmotor_observer.estimation.estimator import Estimator
from dcmotor_observer.estimation.limits import Limits
from dcmotor_observer.estimation.monitor import MonitorSettings
from dcmotor_observer.estimation.stream import SampleAssembler
from dcmotor_observer.estimation.timing import missing_samples
from dcmotor_observer.model.design import ObserverDesign
from dcmotor_observer.model.motors import make_observer_model, MotorParameters
from dcmotor_observer.params.config import load_config

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
SERIES = MotorParameters('series', Rt=7.2, Lt=0.917, J=7.046e-4, Bv=0.004, Laf=0.1236)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)
SERVO = MotorParameters('armature', Rt=1.2, Lt=1e-3, J=1e-4, Bv=6e-5, K=0.039)


def _est(p=CTMS, model='full', monitor=None, noise=0.0, **limits):
    m = make_observer_model(p, model)
    return Estimator(ObserverDesign(m, gains=m.paper_gains), Limits(**limits), monitor, noise)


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
    assert e.counts.skipped['nonfinite:position'] == 2
    assert e.accepted == 18


def test_a_missing_signal_is_a_counted_skip_in_both_paths():
    """Issue: process() raised KeyError where update() skipped."""
    s = _sig(3)
    del s['armature_voltage']
    r = _est().process(s)
    assert [x for _, x in r.skipped] == ['missing:armature_voltage'] * 3
    one = _est()
    assert one.update({k: float(v[0]) for k, v in s.items()}) is None
    assert one.last_skip == 'missing:armature_voltage'


def test_an_overflowing_estimate_is_skipped_in_both_paths_never_published():
    """Issue: series with 10 kV gave armature_current inf in the batch, a skip live."""
    sig = {'t': np.array([0.0, 0.015625]), 'position': np.zeros(2),
           'armature_current': np.full(2, 0.0625), 'armature_voltage': np.full(2, 1e4)}
    batch, one = _est(SERIES), _est(SERIES)
    r = batch.process(sig)
    for v in r.physical.values():
        assert np.all(np.isfinite(v))
    ones = [one.update({k: float(v[i]) for k, v in sig.items()}) for i in range(2)]
    assert [i for i, x in enumerate(ones) if x is not None] == list(r.index)
    assert batch.counts.skipped == one.counts.skipped


def test_after_a_nonfinite_state_the_batch_restarts_as_live_does():
    """Issue: with max_abs_position 1e308, live kept 7 samples and batch 2."""
    n = 9
    sig = {'t': np.arange(n) * 1e-3, 'position': np.full(n, 1e307),
           'armature_current': np.full(n, 0.5), 'armature_voltage': np.full(n, 6.0)}
    batch, one = _est(max_abs_position=1e308), _est(max_abs_position=1e308)
    r = batch.process(sig)
    ones = [one.update({k: float(v[i]) for k, v in sig.items()}) for i in range(n)]
    assert [i for i, x in enumerate(ones) if x is not None] == list(r.index)
    assert batch.counts.skipped == one.counts.skipped
    assert batch.events == one.events


def test_samples_lost_before_the_node_are_counted_from_the_stamps():
    """Issue: on a loaded machine DDS dropped 18 % of the samples and nothing said so."""
    ns = np.arange(100, dtype=np.int64) * 1_000_000 + 5 * 10 ** 18  # 1 kHz, epoch stamps
    keep = np.ones(100, dtype=bool)
    keep[[10, 11, 12, 40]] = False  # 4 lost
    jitter = np.random.default_rng(0).integers(-200_000, 200_000, 100)
    ns = (ns + jitter)[keep]
    one, many = _est(), _est()
    for k in ns.tolist():
        one.seen(k)
    many.seen(ns[:50])
    many.seen(ns[50:])
    assert one.counts.missing == many.counts.missing == 4
    assert missing_samples(np.array([1e-3, 1.4e-3, 1.6e-3, 3e-3, 0.1]), 1e-3, np).tolist() \
        == [0, 0, 1, 2, 99]
    gap = _est()
    gap.seen(0)
    gap.seen(600_000_000)  # a silence over max_gap (0.5 s): gap_reinit, not lost samples
    gap.seen(599_000_000)  # a step back: nothing
    assert gap.counts.missing == 0


def test_a_message_skipped_by_the_stream_is_not_a_missing_sample():
    cfg = load_config(config_path('ctms_current_fed.yaml'))
    stream = cfg.stream()
    for k in range(1, 8):
        name = 'other_joint' if k in (3, 4) else 'motor_joint'  # skipped, not lost
        stream.joint_state(k * 1_000_000, [name], [0.0], [], k * 1_000_000)
    stream.joint_state(10 * 1_000_000, ['motor_joint'], [0.0], [], 0)  # 8 and 9 lost
    assert stream.counts['missing_joint:motor_joint'] == 2
    assert stream.estimator.counts.missing == 2


def test_an_overflowing_single_sample_estimate_is_skipped_and_restarted_not_raised():
    # math.exp raises OverflowError where numpy gives inf: the live path must not raise
    e = _est(SERIES)
    s = {'t': 0.0, 'position': 0.0, 'armature_current': 1.0, 'armature_voltage': 1.0}
    assert e.update(s) is not None
    e.observer.x = [0.0, 5000.0, 0.0]  # ln|i| estimate far off: exp(...) overflows
    assert e.update(dict(s, t=1e-3)) is None
    assert e.counts.skipped['nonfinite_estimate'] == 1
    assert e.update(dict(s, t=2e-3)) is not None and e.events['init'] == 2


def test_assembler_holds_latest_and_reports_missing_or_stale():
    a = SampleAssembler(('armature_current', 'armature_voltage'), stale_timeout=0.5)
    sample = {'t': 0.0, 'position': 1.0}
    assert a.complete(sample, 0.0) == 'waiting_for:armature_current'
    a.hold('armature_current', 0.3, 0.0)
    a.hold('armature_voltage', 5.0, 0.0)
    sample = {'t': 0.1, 'position': 1.0}
    assert a.complete(sample, 0.1) is None
    assert sample == {'t': 0.1, 'position': 1.0, 'armature_current': 0.3,
                      'armature_voltage': 5.0, 'load_torque': 0.0}
    assert a.complete({'t': 1.0, 'position': 1.0}, 1.0) == 'stale:armature_current'


def test_a_design_change_applies_to_the_next_initialisation_too():
    e = _est()
    e.process(_sig())
    e.configure(replace(e.design, initial_velocity=5.0), e.limits)
    e.reset()
    r = e.process(_sig() | {'t': np.arange(10) * 1e-3 + 1.0})
    assert r.physical['velocity'][0] == 5.0


def test_the_outlier_gate_replaces_a_spike_by_the_median_and_keeps_the_sample():
    e = _est(SERVO, 'current_fed', noise=0.1, current_outlier_threshold=5.0)
    n = 20
    s = {'t': np.arange(n) * 1e-3, 'position': np.zeros(n),
         'armature_current': np.full(n, 1.0)}
    s['armature_current'][10] = 4.0
    r = e.process(s)
    assert list(r.index) == list(range(n)) and (10, 'current_outlier') in r.events
    assert e.events['current_outlier'] == 1
    # a real step passes once the window has seen it (4 samples of 7)
    s['armature_current'][12:] = 3.0
    r = _est(SERVO, 'current_fed', noise=0.1, current_outlier_threshold=5.0).process(s)
    flagged = [k for k, ev in r.events if ev == 'current_outlier']
    assert flagged == [10, 12, 13, 14]


floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10))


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


values = st.one_of(st.floats(-10, 10), st.just(np.nan), st.just(1e9), st.just(0.0),
                   st.floats(1e2, 1e4), st.floats(1e-4, 1e-2), st.just(1e307))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([(CTMS, 'full'), (SERIES, 'full'), (FIELD, 'full'),
                        (SERVO, 'current_fed'), (SERVO, 'current_filtered')]),
       st.integers(1, 30), st.booleans(), st.data())
def test_property_the_batch_equals_the_single_sample_definition(pm, n, gate, data):
    """update (the live node) and process (the replay): same skips, events, estimates.

    The fuzzing reaches overflows (large voltages, tiny series currents, positions near
    the float limit), gaps, loops, duplicates, and current outliers with the gate on.
    """
    p, model = pm
    t = np.cumsum(data.draw(arrays(np.float64, n, elements=st.one_of(
        st.floats(-2e-3, 2e-2), st.just(0.0), st.just(0.7), st.just(-1.5)))))
    lim = {'max_abs_position': 1e308, 'max_abs_voltage': 1e6,
           'current_outlier_threshold': 3.0 if gate else 0.0}
    batch_e, one_e = _est(p, model, noise=0.5, **lim), _est(p, model, noise=0.5, **lim)
    sig = {'t': t}
    for name in batch_e.required:
        sig[name] = data.draw(arrays(np.float64, n, elements=values))
    r = batch_e.process(sig)
    ones = [one_e.update({k: float(v[i]) for k, v in sig.items()}) for i in range(n)]
    assert [i for i, x in enumerate(ones) if x is not None] == list(r.index)
    assert batch_e.counts.skipped == one_e.counts.skipped
    assert batch_e.events == one_e.events
    assert batch_e.counts.missing == one_e.counts.missing
    for j, i in enumerate(r.index):
        scale = 1.0 + float(np.max(np.abs(r.states[j])))  # rounding of the largest state
        for k, v in r.physical.items():
            assert np.isclose(ones[i][k], v[j], rtol=1e-9, atol=1e-9 * scale), (k, i)


def _monitor(sigma=(1e-3,), ratio=3.0, **kw):
    return MonitorSettings(residual_std=sigma, output_names=('position',)[:len(sigma)],
                           window=0.05, ratio=ratio, min_duration=0.02, sample_period=1e-3,
                           settle=0.01, **kw)


@settings(max_examples=60, deadline=None)
@given(st.integers(50, 400), st.integers(1, 6), st.floats(0.0, 20.0), st.data())
def test_property_the_monitor_gives_the_same_cut_anywhere(n, chunks, level, data):
    """Residuals of random size, one sample at a time or cut into random blocks: the same
    episodes, times, ratios."""
    from dcmotor_observer.estimation.monitor import ResidualMonitor
    rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 31)))
    t = np.arange(n) * 1e-3
    r = rng.normal(0, 1e-3, size=n) * (1 + level * (np.sin(t * 40) > 0.3))
    a, b = ResidualMonitor(_monitor()), ResidualMonitor(_monitor())
    a.new_estimate(0.0)
    b.new_estimate(0.0)
    for k in range(n):
        a.update(t[k:k + 1], r[k:k + 1, None])
    cuts = sorted(set(data.draw(st.lists(st.integers(1, n - 1), max_size=chunks)))) + [n]
    start = 0
    for c in cuts:
        b.update(t[start:c], r[start:c, None])
        start = c
    for x, y in ((a.state, b.state), (a.period, b.period)):
        assert x.episodes == y.episodes
        assert x.inconsistent_time == pytest.approx(y.inconsistent_time, abs=1e-9)
        assert x.max_ratio == pytest.approx(y.max_ratio, rel=1e-9)
        assert x.first_time == y.first_time


def test_a_monitor_window_below_a_sample_period_still_judges_every_sample():
    """window << sample period: each average is the last sample alone (a = 1), one way
    or the other, never a math domain error."""
    from dcmotor_observer.estimation.monitor import ResidualMonitor
    s = MonitorSettings(residual_std=(1e-3,), output_names=('position',), window=1e-300,
                        ratio=3.0, min_duration=0.002, sample_period=1e-3, settle=0.0,
                        consistency_window=1e-300)
    a, b = ResidualMonitor(s), ResidualMonitor(s)
    t, r = np.arange(20) * 1e-3, np.full(20, 5e-3)  # 5 x the noise throughout
    for k in range(20):
        a.update(t[k:k + 1], r[k:k + 1, None])
    b.update(t, r[:, None])
    assert a.state.last_ratio == pytest.approx((5.0,)) == b.state.last_ratio
    assert a.state.episodes == b.state.episodes == 1


@pytest.mark.parametrize('observer,far_off', [
    ({'observer.model': 'current_fed', 'observer.tuning': 'paper',
      'observer.estimate_load': False, 'observer.certificate_norm': 'spectral'}, True),
    ({'observer.model': 'current_fed', 'observer.tuning': 'auto',
      'observer.estimate_load': False}, False),
    ({}, False)])  # the shipped design: current_filtered, load state, auto
def test_the_monitor_is_quiet_on_a_nominal_run_and_warns_on_unmodelled_friction(
        observer, far_off):
    """The servo without friction (within the noise model): no episode. With Coulomb
    friction the observer does not know: whenever the error is over 10 x the
    noise-predicted one, the monitor must have found an inconsistency."""
    from dcmotor_observer.model.motors import make_plant
    from dcmotor_observer.params.config import build
    from dcmotor_observer.sim.profiles import Profile
    from dcmotor_observer.sim.simulation import run_plant
    cfg = load_config(config_path('small_servo.yaml'))
    values = dict(cfg.values, **observer)
    if observer.get('observer.estimate_load') is False:
        values['model_noise.torque_rate'] = 0.0
    design = build(values)
    for friction in (0.0, 0.035):
        motor = replace(cfg.motor, Fc_pos=friction, Fc_neg=0.8 * friction, Fs=friction)
        sc = replace(cfg.scenario(), plant=make_plant(motor), load=Profile())
        run = run_plant(sc, 6.0, 1e-3)
        est = Estimator(design.design, design.limits, design.monitor,
                        design.sensors.current_noise_std)
        sig = {k: v for k, v in run.measured.items() if k in design.design.model.signals}
        b = est.process({'t': run.t, **sig})
        err = b.physical['velocity'] - run.true['velocity'][b.index]
        rmse = float(np.sqrt(np.mean(err[run.t[b.index] > 1.0] ** 2)))
        ratio = rmse / design.prediction.velocity_std
        if friction == 0.0:
            assert est.monitor.state.episodes == 0, (ratio, est.monitor.state)
            assert ratio < 10
        elif ratio > 10:
            assert est.monitor.state.episodes >= 1, (ratio, est.monitor.state)
        if friction and far_off:  # the paper's current-fed gains: the case
            assert ratio > 10
        print(observer.get('observer.model', 'shipped'), friction, f'error / predicted = '
              f'{ratio:.3g}', f'episodes {est.monitor.state.episodes}')


def test_a_noise_model_too_optimistic_is_said_with_how_far_in_replay(tmp_path):
    """The servo's drive with 5 x the unmodelled torque its file declares (the velocity
    error is then about 2 x the predicted one, as measured on real drives): replay's
    summary says the prediction is too low, by a factor within 1.5 x of the measured
    one, and what to do. With the torque as declared: no word."""
    import re
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.commands.replay import replay
    text = open(config_path('small_servo.yaml'), encoding='utf-8').read()
    cfg = load_config(config_path('small_servo.yaml'))
    for k in (1.0, 5.0):
        path = tmp_path / f'servo_x{k:g}.yaml'
        path.write_text(text.replace(
            f'disturbance_std: {cfg["simulator.disturbance_std"]!r}',
            f'disturbance_std: {k * cfg["simulator.disturbance_std"]!r}'))
        sim = load_config(str(path), observer=False)
        assert sim['simulator.disturbance_std'] == pytest.approx(
            k * cfg['simulator.disturbance_std'])
        bag = tmp_path / f'bag_x{k:g}'
        record(str(path), 7.0, str(bag))
        s = replay(str(bag), str(tmp_path / f'out_x{k:g}'), config_path('small_servo.yaml'),
                   plots=False, progress=False)
        ratio = s['velocity_rmse_vs_truth [rad/s]'] / s['predicted_velocity_noise_std [rad/s]']
        warned = [w for w in s['warnings'] if 'too low' in w]
        if k == 1.0:
            assert ratio < 1.2 and not warned, (ratio, s['warnings'])
            continue
        assert ratio > 1.8, ratio
        assert warned and 'noise model is too optimistic' in warned[0], s['warnings']
        assert 'run identify' in warned[0]
        stated = float(re.search(r'likely about ([0-9.]+) x too low', warned[0]).group(1))
        assert ratio / 1.5 <= stated <= 1.5 * ratio, (stated, ratio)
        assert s['monitor.run_ratio.motor_accel'] > 1.5


@given(st.floats(0.5, 3.0), st.floats(0.5, 3.0))
@settings(max_examples=60, deadline=None)
def test_property_the_velocity_factor_is_continuous_and_1_within_the_prediction(p, a):
    """Shares.factor (the worst velocity error the residuals allow) moves little when the
    residual ratios move little (the old single-cause rule jumped from 1.4 to 1.7 between
    ratios 0.4 % apart), is 1 when no residual exceeds its prediction, and never below."""
    shares = _SERVO.monitor.shares
    f = shares.factor((p, a))
    assert f >= 1.0
    if p <= 1.0 and a <= 1.0:
        assert f == 1.0
    for dp, da in ((1e-4, 0.0), (0.0, 1e-4), (-1e-4, 1e-4)):
        assert abs(shares.factor((p + dp, a + da)) - f) < 0.01, (p, a, dp, da)


_SERVO = load_config(config_path('small_servo.yaml'))


def _ctms_run(scale=None, load=None, seconds=6.0):
    """The CTMS motor simulated (a motor value scaled, or a load the observer does not
    know: ``scale`` = {field: factor} or {field: value} for friction), estimated."""
    from dcmotor_observer.model.motors import make_plant
    from dcmotor_observer.sim.simulation import run_plant
    cfg = load_config(config_path('ctms_pm_motor.yaml'))
    motor = replace(cfg.motor, **{k: getattr(cfg.motor, k) * f if k in ('J', 'Bv') else f
                                  for k, f in (scale or {}).items()})
    sc = replace(cfg.scenario(), plant=make_plant(motor))
    if load is not None:
        sc = replace(sc, load=load)
    run = run_plant(sc, seconds, cfg['observer.sample_period'])
    est = Estimator(cfg.design, cfg.limits, cfg.monitor, cfg.sensors.current_noise_std)
    sig = {k: v for k, v in run.measured.items() if k in cfg.design.model.signals}
    b = est.process({'t': run.t, **sig})
    err = b.physical['velocity'] - run.true['velocity'][b.index]
    rmse = float(np.sqrt(np.mean(err[run.t[b.index] > 1.0] ** 2)))
    return cfg, est, b, {k: v[b.index] for k, v in sig.items()}, \
        rmse / cfg.prediction.velocity_std


def test_the_predicted_spread_of_the_mean_residual_matches_a_nominal_run():
    """noise.mean_residual_std against the moving mean of a simulated run's residuals
    (the model right, the noise as declared): the current's (white noise) within a
    factor 1.6; the position's below 1.6 x (its quantisation error is a sawtooth in a
    moving motor, which averages out faster than white noise of its size: the check of
    the mean is then on the safe side)."""
    from dcmotor_observer.model.linalg import first_order_filter
    cfg, _, b, used, _ = _ctms_run(seconds=20.0)
    mon = cfg.monitor
    a = -np.expm1(-mon.sample_period / mon.window)
    Y, _, _ = cfg.design.model.measurements(used)
    R = Y - b.states @ cfg.design.system.C.T
    m = first_order_filter(np.full(R.shape[1], 1 - a), a * R)
    keep = b.t > b.t[0] + mon.settle + 5 * mon.window
    measured = m[keep].std(axis=0)
    (pos, cur), (pos_pred, cur_pred) = measured, mon.mean_std
    assert cfg.design.system.output_names == ('position', 'armature_current')
    assert cur_pred / 1.6 < cur < 1.6 * cur_pred, (measured, mon.mean_std)
    assert pos < 1.6 * pos_pred, (measured, mon.mean_std)


@pytest.mark.parametrize('case,scale,load', [
    ('nominal', None, None),
    ('coulomb friction 0.02 N*m', {'Fc_pos': 0.02, 'Fc_neg': 0.02, 'Fs': 0.02}, None),
    ('inertia x 3', {'J': 3.0}, None), ('inertia / 3', {'J': 1 / 3}, None),
    ('viscous friction x 10', {'Bv': 10.0}, None),
    ('a load step of 0.01 N*m', None, 0.01)])
def test_the_monitor_finds_every_wrong_model_that_costs_10x_the_predicted_error(
        case, scale, load):
    """The CTMS motor not as its file says (the issue's cases): wherever the velocity
    error is over 10 x the noise-predicted one, the monitor reports an inconsistency
    (the moving mean of the residuals, not only their size); none on the nominal run."""
    from dcmotor_observer.estimation.report import inconsistency
    from dcmotor_observer.sim.profiles import Profile
    cfg, est, _, _, ratio = _ctms_run(scale, None if load is None else
                                      Profile(kind='step', amplitude=load, step_time=3.0))
    state = est.monitor.state
    if case == 'nominal':
        assert ratio < 3 and state.episodes == 0, (ratio, state)
        return
    assert ratio > 10, ratio
    assert state.episodes >= 1, (case, ratio, state)
    text = inconsistency(state, est.monitor.s, cfg.design.estimate_load)
    assert 'the model does not fit the measurements' in text, text
