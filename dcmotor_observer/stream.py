"""Messages in arrival order -> samples: the one path of the live node and the replay.

A :class:`SampleStream` receives the measured signals as they arrive (a JointState's
position, and with ``io.current_source: effort`` its effort as the armature current, or
a scalar such as a current), holds the latest value of every non-trigger signal
(:class:`SampleAssembler`, a zero-order hold), and turns each trigger into a sample for
the :class:`~dcmotor_observer.estimator.Estimator`. The observer node feeds it from
subscriptions, the replay from a bag in log-time order; both call the same functions
with the same times, so their estimates agree.

The topics a design needs are written once, in :func:`input_topics`.
"""

from collections import Counter
from typing import Dict, List, Optional, Sequence, Tuple

from .config import Config
from .estimator import Estimator

NS = 1_000_000_000
# scalar signals that arrive on topics of their own (std_msgs/Float64), by topic name
SCALAR_SIGNALS = ('armature_current', 'field_current', 'armature_voltage', 'field_voltage',
                  'load_torque')
# estimates published (live) and written (replay) as estimate/<name>, where a model has them
ESTIMATED_SIGNALS = ('armature_current', 'field_current', 'load_torque')
JOINT_TOPIC = 'joint_states'


def input_topics(signals: Sequence[str], current_source: str = 'topic'
                 ) -> Tuple[str, Tuple[str, ...], Tuple[str, ...]]:
    """Return (trigger topic, held scalar topics, signals from the JointState).

    The JointState triggers a sample when it carries a needed signal: the position, or
    with ``current_source`` 'effort' the armature current. Otherwise (the sensorless
    field motor with currents on topics) the armature current's topic triggers. The
    known load torque is always held (optional, default 0).
    """
    from_joint = tuple(s for s in ('position', 'armature_current') if s in signals and
                       (s == 'position' or current_source == 'effort'))
    trigger = JOINT_TOPIC if from_joint else 'armature_current'
    held = tuple(s for s in SCALAR_SIGNALS if (s in signals or s == 'load_torque') and
                 s not in from_joint and s != trigger)
    return trigger, held, from_joint


class TimeBase:
    """Seconds relative to an origin, so float64 keeps nanosecond resolution.

    The origin is the whole second of the first stamp seen: an epoch stamp in float64
    seconds would resolve only about 0.2 us.
    """

    def __init__(self):
        """Start without an origin; the first stamp sets it."""
        self.origin_ns: Optional[int] = None

    def seconds(self, ns: int) -> float:
        """Return ns as seconds since the origin."""
        if self.origin_ns is None:
            self.origin_ns = (int(ns) // NS) * NS
        return (int(ns) - self.origin_ns) / NS


class SampleAssembler:
    """Join a trigger's values with the latest values of the held signals.

    ``hold(name, value, t_rx)`` stores a held signal received at t_rx [s];
    ``trigger(t, values, t_rx)`` returns ``(sample, None)`` with every signal, or
    ``(None, reason)`` when a needed held signal has not arrived or is stale. Optional
    signals (the known load torque) default to 0.
    """

    def __init__(self, held: Sequence[str], stale_timeout: float,
                 optional: Sequence[str] = ('load_torque',)):
        """Set which signals are held and when they go stale [s]."""
        self.held = tuple(s for s in held if s not in optional)
        self.optional = tuple(optional)
        self.stale_timeout = stale_timeout
        self._latest: Dict[str, Tuple[float, float]] = {}

    def hold(self, name: str, value: float, t_rx: float) -> None:
        """Store the latest value of a held signal."""
        self._latest[name] = (float(value), float(t_rx))

    def trigger(self, t: float, values: Dict[str, float], t_rx: float
                ) -> Tuple[Optional[Dict[str, float]], Optional[str]]:
        """Return the assembled sample at time t, or None and the reason it cannot be made."""
        sample = dict(values)
        sample['t'] = t
        for name in self.held:
            got = self._latest.get(name)
            if got is None:
                return None, f'waiting_for:{name}'
            value, rx = got
            if t_rx - rx > self.stale_timeout:
                return None, f'stale:{name}'
            sample[name] = value
        for name in self.optional:
            got = self._latest.get(name)
            if got is not None and t_rx - got[1] <= self.stale_timeout:
                sample[name] = got[0]
            else:
                sample.setdefault(name, 0.0)
        return sample, None


class SampleStream:
    """Assemble samples from messages and estimate; see the module docstring."""

    def __init__(self, config: Config):
        """Set up the estimator and the assembler for the configured design."""
        design = config.design
        self.estimator = Estimator(design, config.limits, config.monitor,
                                   config.sensors.current_noise_std)
        self.joint = config['io.joint_name']
        self.current_source = config['io.current_source']
        self.effort_scale = config['io.effort_scale']
        self.time = TimeBase()
        self.trigger_topic, self.held_topics, self.joint_signals = \
            input_topics(design.model.signals, self.current_source)
        self.assembler = SampleAssembler(self.held_topics, config.limits.stale_timeout)
        self.skips: Counter = Counter()  # reasons found before the estimator
        self.period: Counter = Counter()  # skips and accepted samples since take_period()
        self.last_sample: Optional[Dict[str, float]] = None
        self._index: Tuple[Optional[Tuple[str, ...]], int] = (None, -1)

    def reconfigure(self, config: Config) -> None:
        """Apply a new configuration from the next message on, keeping the estimate."""
        self.estimator.configure(config.design, config.limits, config.monitor,
                                 config.sensors.current_noise_std)
        self.assembler.stale_timeout = config.limits.stale_timeout

    @property
    def topics(self) -> List[str]:
        """Return every topic to subscribe to: the held ones first, then the trigger."""
        return list(self.held_topics) + [self.trigger_topic]

    def _skip(self, reason: str) -> None:
        self.skips[reason] += 1
        self.period[reason] += 1

    def _joint_index(self, names: Sequence[str]) -> int:
        key = tuple(names)
        if key != self._index[0]:
            self._index = (key, key.index(self.joint) if self.joint in key else -1)
        return self._index[1]

    def joint_state(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                    efforts: Sequence[float], rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a JointState (stamp 0: use rx_ns); return the sample or None (counted)."""
        k = self._joint_index(names)
        if k < 0:
            self._skip(f'missing_joint:{self.joint}')
            return None
        values = {}
        if 'position' in self.joint_signals:
            if k >= len(positions):
                self._skip('short_position_array')
                return None
            values['position'] = float(positions[k])
        if 'armature_current' in self.joint_signals:
            if k >= len(efforts):
                self._skip('short_effort_array')
                return None
            values['armature_current'] = float(efforts[k]) * self.effort_scale
        return self._trigger(stamp_ns or rx_ns, values, rx_ns)

    def scalar(self, name: str, value: float, rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a scalar signal received at rx_ns; return a sample if it is the trigger."""
        if name == self.trigger_topic:
            return self._trigger(rx_ns, {name: float(value)}, rx_ns)
        self.assembler.hold(name, float(value), rx_ns / NS)
        return None

    def _trigger(self, ns: int, values: Dict[str, float], rx_ns: int):
        sample, why = self.assembler.trigger(self.time.seconds(ns), values, rx_ns / NS)
        if sample is None:
            self._skip(why)
            return None
        sample['stamp_ns'] = ns
        self.last_sample = sample
        return sample

    def process_one(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one assembled sample; None when skipped (counted)."""
        phys = self.estimator.process_one(sample)
        self.period[self.estimator.last_skip if phys is None else 'accepted'] += 1
        return phys

    def reset(self) -> Optional[Dict[str, float]]:
        """Forget the estimate and re-initialise it from the latest sample, if any."""
        self.estimator.reset()
        if self.last_sample is None:
            return None
        return self.process_one(dict(self.last_sample, t=self.last_sample['t']))

    def take_period(self) -> Counter:
        """Return the period's counts (skip reasons, 'accepted') and start a new period."""
        out, self.period = self.period, Counter()
        return out

    @property
    def counts(self) -> Counter:
        """Return every skip reason with its count (message level and sample level)."""
        return self.skips + self.estimator.counts.skipped
