"""The observer node: measured topics in, contraction-certified velocity estimate out.

Subscribes (sensor-data QoS, all remappable):
  joint_states      sensor_msgs/JointState  position [rad] of io.joint_name (trigger)
  armature_current  std_msgs/Float64 [A]    (the trigger of the sensorless field motor)
  field_current     std_msgs/Float64 [A]    (field motor)
  armature_voltage  std_msgs/Float64 [V]    (full observer)
  field_voltage     std_msgs/Float64 [V]    (field motor)
  load_torque       std_msgs/Float64 [N*m]  known load, optional (default 0)
Publishes:
  velocity          std_msgs/Float64 [rad/s] (io.publish_velocity)
  estimate          sensor_msgs/JointState  position [rad], velocity [rad/s], effort =
                                            estimated load [N*m] (estimate_load), stamped
                                            with the measurement time
  estimate/armature_current, estimate/field_current, estimate/load_torque
                    std_msgs/Float64 [A], [A], [N*m], where the model estimates them
                    (io.publish_signal_estimates)
  /diagnostics      diagnostic_msgs/DiagnosticArray
Service:
  ~/reset           std_srvs/Trigger: re-initialise from the latest measurements

Every sample goes through :class:`dcmotor_observer.estimator.Estimator`, the
same code the offline replay runs. The node only translates.
"""

import argparse
from collections import Counter
import functools
import gc
import math
import sys
from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from . import params
from .conversions import certificate_values, estimate_joint_state, kv, LEVEL_NAMES, \
    SENSOR_QOS, stamp_ns
from .params import StartupError
from ..config import build, SCHEMA
from ..stream import ESTIMATED_SIGNALS, SampleStream

PREFIXES = ('motor.', 'observer.', 'limits.', 'io.')


class ObserverNode(Node):
    """Contraction-checked output-injection observer (see the module docstring)."""

    def __init__(self, node_name: str = 'observer', **kwargs):
        """Declare the parameters, check the gains, and wire the topics."""
        super().__init__(node_name, **kwargs)
        cfg = params.load(self, PREFIXES)
        self._values = params.values(self, PREFIXES)
        cert = cfg.design.certificate()
        if not cert.contracting and not cfg['observer.allow_non_contracting']:
            raise StartupError(
                f'the configured gains do not contract: {cert.reason}. Fix the gains, or set '
                'observer.allow_non_contracting: true to run anyway (diagnostics will WARN)')
        if not cert.contracting:
            self.get_logger().warn(f'running with non-contracting gains: {cert.reason}')
        self._cfg, self._cert = cfg, cert
        self._pending: Optional[tuple] = None
        self._joint = cfg['io.joint_name']
        self.stream = SampleStream(cfg.design, cfg.limits, self._joint)
        self.estimator = self.stream.estimator
        self._period_counts = Counter()
        self._period_skips = 0
        self._period_accepted = 0
        self._last_rx: Dict[str, float] = {}
        self.published = 0

        qos = SENSOR_QOS
        # Held inputs are subscribed before the trigger: when both are pending, the
        # executor takes them in this order, so a sample gets the values sent with it.
        self._topics = []
        for name in self.stream.held_topics():
            self.create_subscription(Float64, name, functools.partial(self._on_scalar, name),
                                     qos)
            self._topics.append(name)
        if self.stream.trigger == ('position',):
            self.create_subscription(JointState, 'joint_states', self._on_joint_state, qos)
            self._topics.append('joint_states')
        else:
            self.create_subscription(Float64, self.stream.trigger_topic,
                                     functools.partial(self._on_scalar,
                                                       self.stream.trigger_topic), qos)
            self._topics.append(self.stream.trigger_topic)
        self._pub_velocity = self.create_publisher(Float64, 'velocity', qos)
        self._pub_estimate = self.create_publisher(JointState, 'estimate', qos)
        self._pub_scalar = {name: self.create_publisher(Float64, f'estimate/{name}', qos)
                            for name in ESTIMATED_SIGNALS}
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._out, self._out_estimate = Float64(), JointState()  # reused: publish copies
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_period = cfg['io.diagnostic_period']
        self.create_timer(self._diag_period, self.publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        model = cfg.design.model
        self.get_logger().info(
            f'{model.name} observer ({cfg.motor.kind} motor, {model.equation}), '
            f'{cert.reason}; inputs: {", ".join(self._topics)}')

    # ----------------------------------------------------------------- inputs
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _received(self, topic: str) -> int:
        now = self.get_clock().now().nanoseconds
        self._period_counts[topic] += 1
        self._last_rx[topic] = now * 1e-9
        return now

    def _on_joint_state(self, msg: JointState) -> None:
        now = self._received('joint_states')
        before = sum(self.stream.skips.values())
        sample = self.stream.joint_state(stamp_ns(msg.header.stamp), msg.name, msg.position,
                                         now)
        self._handle(sample, before)

    def _on_scalar(self, name: str, msg: Float64) -> None:
        now = self._received(name)
        before = sum(self.stream.skips.values())
        self._handle(self.stream.scalar(name, msg.data, now), before)

    def _handle(self, sample, skips_before: int) -> None:
        self._period_skips += sum(self.stream.skips.values()) - skips_before
        if sample is not None:
            phys = self.stream.process_one(sample)
            if phys is None:
                self._period_skips += 1
            else:
                self._publish_estimate(phys, sample['stamp_ns'])

    def _publish(self, batch, ns: int) -> None:
        self._period_skips += len(batch.skipped)
        if len(batch.index):
            self._publish_estimate({k: float(v[-1]) for k, v in batch.physical.items()}, ns)

    def _publish_estimate(self, phys: Dict[str, float], ns: int) -> None:
        if not all(math.isfinite(v) for v in phys.values()):
            self.stream.skips['nonfinite_estimate'] += 1  # cannot happen: the core checks
            return
        self._period_accepted += 1
        out = self._out
        if self._cfg['io.publish_velocity']:
            out.data = phys['velocity']
            self._pub_velocity.publish(out)
        self._pub_estimate.publish(estimate_joint_state(ns, self._joint, phys,
                                                        self._out_estimate))
        if self._cfg['io.publish_signal_estimates']:
            for name, pub in self._pub_scalar.items():
                if name in phys:
                    out.data = phys[name]
                    pub.publish(out)
        self.published += 1

    def _on_reset(self, request, response):
        last = self.stream.last_sample
        self._publish(self.stream.reset(), last['stamp_ns'] if last else 0)
        if last is None:
            response.success = True
            response.message = 'estimate cleared; no measurement yet: the next good sample ' \
                               'initialises it'
        elif self.estimator.observer.initialized:
            response.success = True
            response.message = (f're-initialised from the measurement at t = '
                                f'{last["stamp_ns"] * 1e-9:.9f} s')
        else:
            response.success = False
            response.message = ('estimate cleared; the latest measurement was not usable ('
                                f'{self.estimator.last_skip}): the next good sample '
                                'initialises it')
        return response

    # ------------------------------------------------------------- parameters
    def _on_set_parameters(self, changes) -> SetParametersResult:
        """Check a set of changes as a whole: valid values and a contracting observer."""
        values = dict(self._values)
        for p in changes:
            if p.name in SCHEMA:
                values[p.name] = params.as_python(p)
        try:
            cfg = build(values)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=f'rejected: {e}')
        cert = cfg.design.certificate()
        if not cert.contracting and not cfg['observer.allow_non_contracting']:
            return SetParametersResult(
                successful=False,
                reason=f'rejected: the observer would not contract: {cert.reason}')
        self._pending = (values, cfg, cert)
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, changes) -> None:
        """Apply an accepted change from the next sample on, keeping the estimate."""
        if self._pending is None:
            return
        self._values, self._cfg, self._cert = self._pending
        self._pending = None
        self.estimator.set_design(self._cfg.design)
        self.estimator.limits = self._cfg.limits
        self.stream.assembler.stale_timeout = self._cfg.limits.stale_timeout
        self.get_logger().info(f'parameters changed ({", ".join(p.name for p in changes)}): '
                               f'{self._cert.reason}')

    # ------------------------------------------------------------ diagnostics
    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the node's diagnostic status: certificate, rates, skips and level."""
        now = self._now_s()
        st = DiagnosticStatus(name=f'{self.get_name()}: velocity observer',
                              hardware_id=self._joint)
        values = certificate_values(self._cert)
        for topic in self._topics:
            values.append(kv(f'rate.{topic} [Hz]', self._period_counts[topic] /
                             self._diag_period))
            age = now - self._last_rx[topic] if topic in self._last_rx else math.inf
            values.append(kv(f'age.{topic} [s]', age))
        values.append(kv('samples.accepted', self.estimator.accepted))
        values.append(kv('samples.published', self.published))
        skipped = self.stream.counts
        for reason, n in sorted(skipped.items()):
            values.append(kv(f'skipped.{reason}', n))
        for event, n in sorted(self.estimator.events.items()):
            values.append(kv(f'events.{event}', n))
        values.append(kv('skipped_last_period', self._period_skips))
        st.values = values
        trigger_topic = self.stream.trigger_topic
        silent = now - self._last_rx.get(trigger_topic, -math.inf)
        stale = self._cfg.limits.stale_timeout
        missing = [t for t in self._topics if t != 'load_torque' and
                   now - self._last_rx.get(t, -math.inf) > stale]
        if silent > stale:
            st.level = DiagnosticStatus.STALE
            st.message = (f'no {trigger_topic} for {silent:.3g} s' if math.isfinite(silent)
                          else f'no {trigger_topic} received yet')
            if missing:
                st.message += f'; silent inputs: {", ".join(missing)}'
        elif self._period_counts[trigger_topic] and not self._period_accepted:
            st.level = DiagnosticStatus.ERROR
            st.message = f'inputs arrive but no sample was usable (most often: ' \
                         f'{self._most_skipped()})'
            if missing:
                st.message += f'; silent inputs: {", ".join(missing)}'
        elif not self._cert.contracting or missing or self._period_skips:
            st.level = DiagnosticStatus.WARN
            parts = []
            if not self._cert.contracting:
                parts.append('gains do not contract (allowed by '
                             'observer.allow_non_contracting)')
            if missing:
                parts.append(f'silent inputs: {", ".join(missing)}')
            if self._period_skips:
                parts.append(f'{self._period_skips} samples skipped '
                             f'(most often: {self._most_skipped()})')
            st.message = '; '.join(parts)
        else:
            st.level = DiagnosticStatus.OK
            st.message = (f'{self._period_accepted / self._diag_period:.0f} samples/s, '
                          f'certified rate {self._cert.rate:.4g} 1/s')
        st.message = f'{LEVEL_NAMES[st.level]}: {st.message}'
        return st

    def _most_skipped(self) -> str:
        counts = self.stream.counts
        return max(counts.items(), key=lambda kv_: kv_[1])[0] if counts else '?'

    def publish_diagnostics(self) -> None:
        """Publish /diagnostics and start a new counting period."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self._pub_diag.publish(arr)
        self._period_counts.clear()
        self._period_skips = 0
        self._period_accepted = 0


def make_executor(kind: str):
    """Return the executor: 'single' (SingleThreadedExecutor) or 'events' (EventsExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin(executor) -> None:
    """Spin until shutdown.

    The EventsExecutor of the Jazzy rclpy wheels (7.1.x) runs no callback in ``spin()``
    (it loops at full CPU; measured here), while its ``spin_once`` works: so it is
    driven by ``spin_once`` with a timeout, which also lets shutdown end the loop.
    """
    if isinstance(executor, SingleThreadedExecutor):
        executor.spin()
        return
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


def run(node_factory, argv=None) -> int:
    """Spin a node in the ros2/demos style; return the exit status."""
    args = rclpy.utilities.remove_ros_args(argv if argv is not None else sys.argv)[1:]
    p = argparse.ArgumentParser()
    p.add_argument('--executor', choices=('single', 'events'), default='single',
                   help='rclpy executor (events: experimental, about 5x cheaper per message)')
    opts, _ = p.parse_known_args(args)
    rclpy.init(args=argv)
    node = None
    status = 0
    try:
        node = node_factory()
        # the start-up objects (rclpy, numpy, scipy: ~60,000) never become garbage: moved
        # out of the collector's reach, its passes get cheaper (8 us of 49 per sample here)
        gc.freeze()
        executor = make_executor(opts.executor)
        executor.add_node(node)
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as e:
        rclpy.logging.get_logger('dcmotor_observer').fatal(str(e))
        status = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def main(argv=None) -> None:
    """Entry point of ``ros2 run dcmotor_observer observer``."""
    sys.exit(run(ObserverNode, argv))


if __name__ == '__main__':
    main()
