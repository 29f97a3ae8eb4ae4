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

"""The observer node: measured topics in, contraction-certified velocity estimates out.

One joint (``io.joint_name``) or many (``io.joint_names``: each with its own motor,
observer, limits and certificate, see :mod:`dcmotor_observer.params.joints`).

Subscribes (sensor-data QoS, all remappable):
  joint_states      sensor_msgs/JointState  position [rad] of each joint (the trigger);
                                            effort = armature current [A / io.effort_scale]
                                            with io.current_source: effort
  armature_current  std_msgs/Float64 [A]    (io.current_source: topic; the trigger of the
                                            sensorless field motor)
  field_current     std_msgs/Float64 [A]    (field motor)
  armature_voltage  std_msgs/Float64 [V]    (observer.model: full)
  field_voltage     std_msgs/Float64 [V]    (field motor)
  load_torque       std_msgs/Float64 [N*m]  known load, optional (default 0)
  (many joints: the Float64 inputs are <joint>/armature_current, ...)
Publishes:
  estimate          sensor_msgs/JointState  position [rad], velocity [rad/s], effort =
                                            estimated load [N*m] (estimate_load), stamped
                                            with the measurement; many joints: every joint
                                            estimated from one input message, in one message
  velocity          std_msgs/Float64 [rad/s] (one joint; io.publish_velocity)
  estimate/<signal> std_msgs/Float64: the currents [A] and load torque [N*m] the model
                    estimates (one joint; io.publish_signal_estimates)
  /diagnostics      diagnostic_msgs/DiagnosticArray, one status per joint
Services:
  ~/reset           std_srvs/Trigger: re-initialise every joint from its latest measurement
  ~/<joint>/reset   std_srvs/Trigger: the same for one joint (many joints)

Every sample goes through :class:`dcmotor_observer.estimation.stream.SampleStream` and the
:class:`~dcmotor_observer.estimation.estimator.Estimator`, the same code the offline replay runs.
The node only translates messages and parameters.

A parameter change that needs the tuner (observer.tuning auto or max_rate without stored
gains that hold) is checked at once (values, ranges) and tuned on a worker thread: the
old gains keep estimating every sample, and the new certified gains take over at the next
sample once they are ready. A change the tuner cannot certify is undone (the parameters
go back to their old values) and the reason is logged and shown in the diagnostics, which
also say while a retune is in progress. The tuned gains are written back into
observer.tuned_* (``ros2 param dump`` then gives a file that starts without tuning).
"""

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
import functools
import time
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from . import params
from .channel import Channel, channel_status
from .conversions import SENSOR_QOS, stamp_ns
from .params import StartupError
from .runner import main_for, StopFlag
from ..estimation.stream import ESTIMATED_SIGNALS, JOINT_TOPIC, NS
from ..io.cdr import float64_message, float64_value, JointStateReader, JointStateWriter
from ..params.config import build, Config, manual_gains_of, runs_tuner, tuned_parameters
from ..params.joints import joint_values, split_name
from ..params.schema import NODES, per_joint, SCHEMA

NODE = NODES['observer']
TUNED = ('observer.tuned_gains', 'observer.tuned_metric', 'observer.tuned_fingerprint')
LISTENER_PERIOD = 0.2  # [s]: how often the optional topics' subscribers are counted


@dataclass
class Retune:
    """A parameter change being tuned off the executor, and what it replaces."""

    future: Future
    names: Tuple[str, ...]     # the parameters changed
    previous: Dict[str, Any]   # their values before the change (a rejection restores them)
    samples: int = 0           # samples estimated with the old gains meanwhile
    outcome: str = ''          # 'applied (...) ...' or 'rejected (...): ...'


def _tune_joints(requests: Dict[str, Dict[str, Any]]) -> Dict[str, tuple]:
    """Build and certify each joint's configuration (the worker thread's job)."""
    out = {}
    for joint, values in requests.items():
        cfg = build(values, strict=False)
        out[joint] = (cfg, cfg.design.certificate())
    return out


def _check_contraction(joint: str, cfg: Config, cert, multi: bool) -> None:
    where = f'joint {joint}: ' if multi else ''
    if not cert.contracting and not cfg['observer.allow_non_contracting']:
        raise StartupError(
            f'{where}the configured gains do not contract: {cert.reason}. Fix the gains, or '
            'set observer.allow_non_contracting: true to run anyway (diagnostics will WARN)')


class ObserverNode(Node):
    """Contraction-checked output-injection observer (see the module docstring)."""

    def __init__(self, node_name: str = 'observer', stop: Optional[StopFlag] = None,
                 **kwargs):
        """Declare the parameters, check the gains, and wire the topics."""
        super().__init__(node_name, **kwargs)
        configs = params.load_joints(self, NODE)
        self._values = params.values(self, NODE)
        self.multi = len(configs) > 1 or bool(self._values['io.joint_names'])
        self.joints = tuple(configs)
        self.channels = self._make_channels(configs)
        first = self.channels[self.joints[0]]
        self.stream, self.estimator = first.stream, first.stream.estimator  # one joint
        self._pending: Optional[tuple] = None
        self.published = 0  # estimate messages
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='retune')
        self.retune: Optional[Retune] = None      # in progress
        self.last_retune: Optional[Retune] = None  # finished
        self._undo: Optional[Dict[str, Any]] = None  # values a rejection is restoring
        self._subscribe()
        self._advertise(first.cfg)
        self._diag_period = first.cfg['io.diagnostic_period']
        self.create_timer(self._diag_period, self.publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._write_back({j: c for j, c in configs.items() if runs_tuner(c.values)})
        for ch in self.channels.values():
            model = ch.cfg.design.model
            self.get_logger().info(
                f'{ch.joint + ": " if self.multi else ""}{model.name} observer '
                f'({ch.cfg.motor.kind} motor, {model.equation}), {ch.cert.reason}; inputs: '
                f'{", ".join(ch.topic(t) for t in ch.stream.topics)}')

    def _make_channels(self, configs: Dict[str, Config]) -> Dict[str, Channel]:
        """Certify each joint's gains (refusing non-contracting ones unless allowed)."""
        channels: Dict[str, Channel] = {}
        for joint, cfg in configs.items():
            cert = cfg.design.certificate()
            _check_contraction(joint, cfg, cert, self.multi)
            if not cert.contracting:
                self.get_logger().warn(f'{joint}: running with non-contracting gains: '
                                       f'{cert.reason}')
            channels[joint] = Channel(joint, cfg, cert, f'{joint}/' if self.multi else '')
        return channels

    def _subscribe(self) -> None:
        """Subscribe to every joint's inputs (serialized messages, decoded here)."""
        qos = SENSOR_QOS
        # Held inputs are subscribed before the trigger: when both are pending, the
        # executor takes them in this order, so a sample gets the values sent with it.
        for ch in self.channels.values():
            for name in ch.stream.held_topics:
                self.create_subscription(Float64, ch.topic(name),
                                         functools.partial(self._on_scalar, ch, name), qos,
                                         raw=True)
        self._joint_channels = [ch for ch in self.channels.values()
                                if ch.stream.trigger_topic == JOINT_TOPIC]
        for ch in self.channels.values():
            trigger = ch.stream.trigger_topic
            if trigger != JOINT_TOPIC:
                self.create_subscription(Float64, ch.topic(trigger),
                                         functools.partial(self._on_scalar, ch, trigger), qos,
                                         raw=True)
        if self._joint_channels:
            # serialized: decoded by cdr.JointStateReader (1 us, rclpy's message ~13 us)
            self.create_subscription(JointState, JOINT_TOPIC, self._on_joint_state, qos,
                                     raw=True)
        self._reader = JointStateReader()

    def _advertise(self, first: Config) -> None:
        """Create the publishers and the reset services."""
        qos = SENSOR_QOS
        self._node_clock = self.get_clock()
        self._writers: Dict[tuple, JointStateWriter] = {}  # (names, lengths) -> writer
        self._pub_estimate = self.create_publisher(JointState, 'estimate', qos)
        self._optional: Tuple[tuple, ...] = ()  # (signal, publisher) to publish to
        if not self.multi:
            self._pub_velocity = self.create_publisher(Float64, 'velocity', qos)
            self._pub_scalar = {name: self.create_publisher(Float64, f'estimate/{name}', qos)
                                for name in self._estimated(first)}
            self._count_listeners()
            # the optional topics go out only to subscribers: counted 5 times a second (a
            # count per sample and topic cost 2-3 us each), so a new subscriber's first
            # 0.2 s may be missed
            self.create_timer(LISTENER_PERIOD, self._count_listeners)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        if self.multi:
            for joint in self.joints:
                self.create_service(Trigger, f'~/{joint}/reset',
                                    functools.partial(self._on_reset, joints=(joint,)))

    def _configure(self, joint: str, cfg: Config, cert) -> None:
        """Apply an accepted configuration to a joint from the next sample on."""
        self.channels[joint].configure(cfg, cert)
        if not self.multi:  # io.publish_* may have changed
            self._count_listeners()

    def _count_listeners(self) -> None:
        """Note the optional topics (velocity, estimate/<signal>) to publish: on, and heard."""
        cfg = self.channels[self.joints[0]].cfg
        out = []
        if cfg['io.publish_velocity'] and self._pub_velocity.get_subscription_count() > 0:
            out.append(('velocity', self._pub_velocity))
        if cfg['io.publish_signal_estimates']:
            out += [(name, pub) for name, pub in self._pub_scalar.items()
                    if pub.get_subscription_count() > 0]
        self._optional = tuple(out)

    @staticmethod
    def _estimated(cfg: Config):
        """Return the estimate/<signal> topics this model publishes (no others advertised)."""
        phys = cfg.design.physical_one([0.0] * cfg.design.system.n,
                                       {s: 1.0 for s in cfg.design.model.signals})
        return [n for n in ESTIMATED_SIGNALS if n in phys]

    # ----------------------------------------------------------------- inputs
    def _now_ns(self) -> int:
        """Return the node clock's time [ns] (the system's while no /clock drives it)."""
        clock = self._node_clock
        return clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()

    def _on_joint_state(self, data: bytes) -> None:
        self._poll_retune()
        now = self._now_ns()
        got = self._reader.read(data)
        if got is not None:
            ns, names, positions, _, efforts = got
        else:  # another encapsulation (big endian, XCDR2): rclpy's own deserializer
            msg = self._deserialize(data, JointState, self._joint_channels)
            if msg is None:
                return
            ns, names, positions, efforts = \
                stamp_ns(msg.header.stamp), msg.name, msg.position, msg.effort
        out = []
        for ch in self._joint_channels:
            ch.rx_counts[JOINT_TOPIC] += 1
            ch.last_rx[JOINT_TOPIC] = now * 1e-9
            sample = ch.stream.joint_state(ns, names, positions, efforts, now)
            if sample is not None:
                phys = ch.stream.update(sample)
                if phys is not None:
                    out.append((ch, phys))
        if out:
            self._publish(out, ns or now)

    @staticmethod
    def _deserialize(data: bytes, msg_type, channels: List[Channel]):
        """Return the message rclpy decodes from ``data``, or None (counted as skipped)."""
        try:
            return deserialize_message(data, msg_type)
        except Exception:  # rclpy raises its own error types; a node never dies of one
            for ch in channels:
                ch.stream.skip('undecodable_message')
            return None

    def _on_scalar(self, ch: Channel, name: str, data: bytes) -> None:
        self._poll_retune()
        now = self._now_ns()
        ch.rx_counts[name] += 1
        ch.last_rx[name] = now * 1e-9
        value = float64_value(data)
        if value is None:  # not CDR little endian: rclpy's own deserializer
            msg = self._deserialize(data, Float64, [ch])
            if msg is None:
                return
            value = msg.data
        sample = ch.stream.scalar(name, value, now)
        if sample is not None:
            phys = ch.stream.update(sample)
            if phys is not None:
                self._publish([(ch, phys)], sample['stamp_ns'])

    def _publish(self, estimates: List[Tuple[Channel, Dict[str, float]]], ns: int) -> None:
        """Publish the estimates of one input message (one joint, or several)."""
        self.published += 1
        if self.retune is not None:
            self.retune.samples += 1
        if self._optional:
            phys = estimates[0][1]
            for name, pub in self._optional:
                pub.publish(float64_message(phys[name]))
        names, position, velocity, effort = [], [], [], []
        for ch, phys in estimates:  # one loop, no comprehension: the per-sample path
            ch.published += 1
            names.append(ch.joint)
            velocity.append(phys['velocity'])
            if 'position' in phys:
                position.append(phys['position'])
            if 'load_torque' in phys:
                effort.append(phys['load_torque'])
        # an array is filled only when every joint has it (JointState: empty or full)
        if len(position) < len(names):
            position = ()
        if len(effort) < len(names):
            effort = ()
        self._pub_estimate.publish(self._writer(tuple(names), len(position), len(effort))
                                   .write(ns, position, velocity, effort))

    def _writer(self, names: Tuple[str, ...], n_position: int,
                n_effort: int) -> JointStateWriter:
        """Return the serializer of estimates of these joints (velocity of each)."""
        key = (names, n_position, n_effort)
        writer = self._writers.get(key)
        if writer is None:
            writer = self._writers[key] = JointStateWriter(names, n_position, len(names),
                                                           n_effort)
        return writer

    def _on_reset(self, request, response, joints: Optional[Tuple[str, ...]] = None):
        """Re-initialise the joints (all by default); the response says how each went."""
        done, notes, ok = [], [], True
        for joint in joints or self.joints:
            ch = self.channels[joint]
            last = ch.stream.last_sample
            phys = ch.stream.reset()
            where = f'{joint}: ' if self.multi else ''
            if last is None:
                notes.append(f'{where}estimate cleared; no measurement yet: the next good '
                             'sample initialises it')
            elif phys is not None:
                done.append((ch, phys, last['stamp_ns']))
                ns = last['stamp_ns']
                notes.append(f'{where}re-initialised from the measurement at t = '
                             f'{ns // NS}.{ns % NS:09d} s')
            else:
                ok = False
                notes.append(f'{where}estimate cleared; the latest measurement was not usable '
                             f'({ch.stream.estimator.last_skip}): the next good sample '
                             'initialises it')
        for ch, phys, ns in done:
            self._publish([(ch, phys)], ns)
        response.success = ok
        response.message = '; '.join(notes)
        return response

    # ------------------------------------------------------------- parameters
    def _joint_of(self, name: str) -> Tuple[Optional[str], str]:
        """Return (joint, schema name) of a declared parameter (joint None: shared)."""
        split = split_name(name, self.joints) if self.multi else None
        return (split[0], split[1]) if split else (None, name)

    def _on_set_parameters(self, changes) -> SetParametersResult:
        """Check a set of changes as a whole: valid values and a contracting observer.

        Many joints: a change of <joint>.<name> re-checks that joint; the shared values
        of per-joint names are read-only (set them per joint). Switching observer.tuning
        to manual with no gains given keeps the gains in use (they are then written into
        observer.gains or observer.gain_matrix); any other tuning ignores stale manual
        gains. A change that needs the tuner is accepted once its values are valid and
        tuned off the executor (:meth:`_finish_retune` applies or undoes it).
        """
        if self._undo is not None and all(
                p.name in self._undo and p.value == self._undo[p.name].value for p in changes):
            self._pending = ('undo', [p.name for p in changes])
            return SetParametersResult(successful=True)
        changes = [p for p in changes if not params.unchanged(
            p, self._values, SCHEMA.get(self._joint_of(p.name)[1]))]
        if not changes:  # e.g. ros2 param load of the node's own dump: nothing to do
            return SetParametersResult(successful=True)
        values = dict(self._values)
        changed: Dict[Optional[str], List[str]] = {}
        for p in changes:
            joint, base = self._joint_of(p.name)
            if base not in SCHEMA:
                continue
            refused = self._read_only(p.name, joint, base)
            if refused:
                return SetParametersResult(successful=False, reason=refused)
            values[p.name] = params.as_python(p, SCHEMA[base])
            changed.setdefault(joint, []).append(base)
        affected = self.joints if None in changed else tuple(changed)
        fills, pending, deferred = {}, {}, {}
        for joint in affected:
            names = changed.get(joint, []) + changed.get(None, [])
            fills.update(self._keep_gains(joint, names, values))
            try:
                checked = self._check_joint(joint, values)
            except ValueError as e:
                where = f'joint {joint}: ' if self.multi else ''
                return SetParametersResult(successful=False, reason=f'rejected: {where}{e}')
            if checked is None:
                deferred[joint] = joint_values(values, joint)
            else:
                pending[joint] = checked
        previous = {p.name: self.get_parameter(p.name) for p in changes
                    if self.has_parameter(p.name)}
        self._pending = (values, pending, fills, deferred, previous)
        return SetParametersResult(successful=True)

    def _read_only(self, name: str, joint: Optional[str], base: str) -> Optional[str]:
        """Return why a parameter cannot change now, or None (it can)."""
        shared_of_many = self.multi and joint is None and per_joint(base)
        if NODE.takes_at_runtime(base) and not shared_of_many:
            return None
        why = (f'set it per joint ({", ".join(f"{j}.{base}" for j in self.joints)})'
               if shared_of_many and NODE.takes_at_runtime(base) else
               'restart the node to change it')
        return f'rejected: {name} is read-only after start ({why})'

    def _keep_gains(self, joint: str, names: List[str], values: Dict[str, Any]) -> dict:
        """Switched to manual with no gains given: keep the joint's gains in use (filled in)."""
        key = f'{joint}.' if self.multi else ''
        if 'observer.tuning' not in names or values[key + 'observer.tuning'] != 'manual' or \
                values[key + 'observer.gains'] or values[key + 'observer.gain_matrix']:
            return {}
        fill = {key + k: v for k, v in manual_gains_of(self.channels[joint].cfg.design).items()}
        values.update(fill)
        return fill

    def _check_joint(self, joint: str, values: Dict[str, Any]):
        """Return a joint's (config, certificate) for new values; None: the tuner must run.

        Raises ValueError naming what is wrong, also gains that would not contract.
        """
        flat = joint_values(values, joint)
        if runs_tuner(build(flat, observer=False, strict=False).values):
            return None
        cfg = build(flat, strict=False)
        cert = cfg.design.certificate()
        if not cert.contracting and not cfg['observer.allow_non_contracting']:
            raise ValueError(f'the observer would not contract: {cert.reason}')
        return cfg, cert

    def _post_set_parameters(self, changes) -> None:
        """Apply an accepted change from the next sample on, keeping the estimate."""
        if self._pending is None:
            return
        if self._pending[0] == 'undo':
            for name in self._pending[1]:
                self._values[name] = self._undo.pop(name).value
            if not self._undo:
                self._undo = None
            self._pending = None
            return
        self._values, pending, fill, deferred, previous = self._pending
        self._pending = None
        names = [p.name for p in changes]
        quiet = all(self._joint_of(n)[1] in TUNED for n in names)
        for joint, (cfg, cert) in pending.items():
            self._configure(joint, cfg, cert)
            if not quiet:
                self.get_logger().info(f'parameters changed ({", ".join(names)})'
                                       f'{" for " + joint if self.multi else ""}: '
                                       f'{cert.reason}')
        for joint, (cfg, _) in pending.items():
            for w in cfg.warnings:
                self.get_logger().warn(w)
        if deferred:
            self._start_retune(deferred, names, previous)
        if fill:  # show the gains manual tuning now uses (after this callback returns)
            self._set_later([Parameter(k, Parameter.Type.DOUBLE_ARRAY, v)
                             for k, v in fill.items()])

    def _set_later(self, parameters: List[Parameter]) -> None:
        """Set parameters together from a one-shot timer (not inside a parameter callback)."""
        timer = None

        def fire():
            timer.cancel()
            self.destroy_timer(timer)
            self.set_parameters_atomically(parameters)
        timer = self.create_timer(0.0, fire)

    # ------------------------------------------------------------------ retune
    def _start_retune(self, requests: Dict[str, dict], names: List[str],
                      previous: Dict[str, Parameter]) -> None:
        """Tune the joints' new values on the worker; the old gains go on meanwhile."""
        old = self.retune
        if old is not None:  # superseded: a rejection restores the values before both
            names = list(dict.fromkeys(list(old.names) + names))
            previous = {**previous, **old.previous}
        self.retune = Retune(self._worker.submit(_tune_joints, requests), tuple(names),
                             previous)
        self.get_logger().info(f'retune started ({", ".join(names)}): the gains in use '
                               'estimate until the new ones are certified')

    def _poll_retune(self) -> None:
        """Apply or undo the retune in progress if its tuning has finished (cheap)."""
        if self.retune is not None and self.retune.future.done():
            self._finish_retune()

    def _finish_retune(self) -> None:
        """Apply a finished retune at this sample boundary, or undo its parameters."""
        r, self.retune = self.retune, None
        reason, results = '', {}
        try:
            results = r.future.result()
        except Exception as e:  # noqa: B902 (the tuner's error is the reason; never fatal)
            reason = str(e) or type(e).__name__
        for joint, (cfg, cert) in results.items():
            if not cert.contracting and not cfg['observer.allow_non_contracting']:
                where = f'joint {joint}: ' if self.multi else ''
                reason = f'{where}the observer would not contract: {cert.reason}'
        what = ', '.join(r.names)
        if reason:
            r.outcome = f'rejected ({what}): {reason}; the parameters are restored'
            self.get_logger().error(f'retune {r.outcome}')
            self._undo = dict(r.previous)
            self._set_later(list(r.previous.values()))
        else:
            for joint, (cfg, cert) in results.items():
                self._configure(joint, cfg, cert)
                for w in cfg.warnings:
                    self.get_logger().warn(w)
            reasons = '; '.join(f'{j + ": " if self.multi else ""}{c.reason}'
                                for j, (_, c) in results.items())
            r.outcome = f'applied ({what}) after {r.samples} samples with the old gains'
            self.get_logger().info(f'retune {r.outcome}: {reasons}')
            self._write_back({j: cfg for j, (cfg, _) in results.items()})
        self.last_retune = r

    def _write_back(self, configs: Dict[str, Config]) -> None:
        """Store freshly tuned gains in observer.tuned_* (a dump then starts instantly)."""
        out = [Parameter(name, Parameter.Type.STRING if isinstance(value, str)
                         else Parameter.Type.DOUBLE_ARRAY, value)
               for name, value in tuned_parameters(configs, self.multi).items()]
        if out:
            self._set_later(out)

    def destroy_node(self) -> None:
        """Stop the tuning worker (a retune in progress is dropped), then the node."""
        self._worker.shutdown(wait=False, cancel_futures=True)
        super().destroy_node()

    # ------------------------------------------------------------ diagnostics
    def diagnostic_status(self, joint: Optional[str] = None) -> DiagnosticStatus:
        """Return one joint's diagnostic status (default: the first joint)."""
        self._poll_retune()
        ch = self.channels[joint or self.joints[0]]
        now = self.get_clock().now().nanoseconds * 1e-9
        return channel_status(ch, now, self.get_name(), self._diag_period, self.multi,
                              self.retune_status())

    def retune_status(self) -> Tuple[str, str]:
        """Return (state, last outcome) of the off-executor retune, in words."""
        r = self.retune
        state = (f'in progress ({", ".join(r.names)}): {r.samples} samples so far with the '
                 'gains in use') if r is not None else 'idle'
        return state, self.last_retune.outcome if self.last_retune is not None else 'none'

    def publish_diagnostics(self) -> None:
        """Publish /diagnostics (one status per joint) and start a new counting period."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status(j) for j in self.joints]
        self._pub_diag.publish(arr)


main = main_for(ObserverNode)


if __name__ == '__main__':
    main()
