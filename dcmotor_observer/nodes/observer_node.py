"""The observer node: measured topics in, contraction-certified velocity estimate out.

Subscribes (sensor-data QoS, all remappable):
  joint_states      sensor_msgs/JointState  position [rad] of io.joint_name (the trigger);
                                            effort = armature current [A / io.effort_scale]
                                            with io.current_source: effort
  armature_current  std_msgs/Float64 [A]    (io.current_source: topic; the trigger of the
                                            sensorless field motor)
  field_current     std_msgs/Float64 [A]    (field motor)
  armature_voltage  std_msgs/Float64 [V]    (observer.model: full)
  field_voltage     std_msgs/Float64 [V]    (field motor)
  load_torque       std_msgs/Float64 [N*m]  known load, optional (default 0)
Publishes:
  velocity          std_msgs/Float64 [rad/s] (io.publish_velocity)
  estimate          sensor_msgs/JointState  position [rad], velocity [rad/s], effort =
                                            estimated load [N*m] (estimate_load), stamped
                                            with the measurement time
  estimate/<signal> std_msgs/Float64: the currents [A] and load torque [N*m] the model
                    estimates (io.publish_signal_estimates); only those it has
  /diagnostics      diagnostic_msgs/DiagnosticArray
Service:
  ~/reset           std_srvs/Trigger: re-initialise from the latest measurements

Every sample goes through :class:`dcmotor_observer.stream.SampleStream` and the
:class:`~dcmotor_observer.estimator.Estimator`, the same code the offline replay runs.
The node only translates messages and parameters.
"""

import functools
import math
from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from . import params
from .conversions import certificate_values, estimate_joint_state, kv, LEVEL_NAMES, \
    SENSOR_QOS, stamp_ns, values_of
from .params import StartupError
from .runner import main_for, StopFlag
from ..config import build, Config, manual_gains_of
from ..report import disturbance_report, inconsistency, noise_report
from ..schema import NODES, SCHEMA
from ..stream import ESTIMATED_SIGNALS, JOINT_TOPIC, SampleStream

NODE = NODES['observer']


class ObserverNode(Node):
    """Contraction-checked output-injection observer (see the module docstring)."""

    def __init__(self, node_name: str = 'observer', stop: Optional[StopFlag] = None,
                 **kwargs):
        """Declare the parameters, check the gains, and wire the topics."""
        super().__init__(node_name, **kwargs)
        cfg = params.load(self, NODE)
        self._values = params.values(self, NODE)
        cert = cfg.design.certificate()
        if not cert.contracting and not cfg['observer.allow_non_contracting']:
            raise StartupError(
                f'the configured gains do not contract: {cert.reason}. Fix the gains, or set '
                'observer.allow_non_contracting: true to run anyway (diagnostics will WARN)')
        if not cert.contracting:
            self.get_logger().warn(f'running with non-contracting gains: {cert.reason}')
        self._cfg, self._cert = cfg, cert
        self._reports = self._report_fields(cfg, cert)
        self._pending: Optional[tuple] = None
        self._joint = cfg['io.joint_name']
        self.stream = SampleStream(cfg)
        self.estimator = self.stream.estimator
        self._rx_counts: Dict[str, int] = dict.fromkeys(self.stream.topics, 0)
        self._last_rx: Dict[str, float] = {}
        self.published = 0

        qos = SENSOR_QOS
        # Held inputs are subscribed before the trigger: when both are pending, the
        # executor takes them in this order, so a sample gets the values sent with it.
        for name in self.stream.held_topics:
            self.create_subscription(Float64, name, functools.partial(self._on_scalar, name),
                                     qos)
        trigger = self.stream.trigger_topic
        if trigger == JOINT_TOPIC:
            self.create_subscription(JointState, JOINT_TOPIC, self._on_joint_state, qos)
        else:
            self.create_subscription(Float64, trigger,
                                     functools.partial(self._on_scalar, trigger), qos)
        self._pub_velocity = self.create_publisher(Float64, 'velocity', qos)
        self._pub_estimate = self.create_publisher(JointState, 'estimate', qos)
        self._pub_scalar = {name: self.create_publisher(Float64, f'estimate/{name}', qos)
                            for name in self._estimated(cfg)}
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
            f'{cert.reason}; inputs: {", ".join(self.stream.topics)}')

    @staticmethod
    def _estimated(cfg: Config):
        """Return the estimate/<signal> topics this model publishes (no others advertised)."""
        phys = cfg.design.physical_one([0.0] * cfg.design.system.n,
                                       {s: 1.0 for s in cfg.design.model.signals})
        return [n for n in ESTIMATED_SIGNALS if n in phys]

    @staticmethod
    def _report_fields(cfg: Config, cert) -> dict:
        out = dict(noise_report(cfg))
        out.update(disturbance_report(cfg, cert))
        return out

    # ----------------------------------------------------------------- inputs
    def _received(self, topic: str) -> int:
        now = self.get_clock().now().nanoseconds
        self._rx_counts[topic] += 1
        self._last_rx[topic] = now * 1e-9
        return now

    def _on_joint_state(self, msg: JointState) -> None:
        now = self._received(JOINT_TOPIC)
        sample = self.stream.joint_state(stamp_ns(msg.header.stamp), msg.name, msg.position,
                                         msg.effort, now)
        if sample is not None:
            self._estimate(sample)

    def _on_scalar(self, name: str, msg: Float64) -> None:
        now = self._received(name)
        sample = self.stream.scalar(name, msg.data, now)
        if sample is not None:
            self._estimate(sample)

    def _estimate(self, sample: dict) -> None:
        phys = self.stream.process_one(sample)
        if phys is not None:
            self._publish_estimate(phys, sample['stamp_ns'])

    def _publish_estimate(self, phys: Dict[str, float], ns: int) -> None:
        out = self._out
        if self._cfg['io.publish_velocity']:
            out.data = phys['velocity']
            self._pub_velocity.publish(out)
        self._pub_estimate.publish(estimate_joint_state(ns, self._joint, phys,
                                                        self._out_estimate))
        if self._cfg['io.publish_signal_estimates']:
            for name, pub in self._pub_scalar.items():
                out.data = phys[name]
                pub.publish(out)
        self.published += 1

    def _on_reset(self, request, response):
        last = self.stream.last_sample
        phys = self.stream.reset()
        if phys is not None:
            self._publish_estimate(phys, last['stamp_ns'])
        if last is None:
            response.success = True
            response.message = 'estimate cleared; no measurement yet: the next good sample ' \
                               'initialises it'
        elif phys is not None:
            response.success = True
            ns = last['stamp_ns']
            response.message = (f're-initialised from the measurement at t = '
                                f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s')
        else:
            response.success = False
            response.message = ('estimate cleared; the latest measurement was not usable ('
                                f'{self.estimator.last_skip}): the next good sample '
                                'initialises it')
        return response

    # ------------------------------------------------------------- parameters
    def _on_set_parameters(self, changes) -> SetParametersResult:
        """Check a set of changes as a whole: valid values and a contracting observer.

        Switching observer.tuning to manual with no gains given keeps the gains in use
        (they are then written into observer.gains or observer.gain_matrix); any other
        tuning ignores stale manual gains.
        """
        values = dict(self._values)
        names = []
        for p in changes:
            if p.name in SCHEMA:
                if not NODE.takes_at_runtime(p.name):
                    return SetParametersResult(successful=False,
                                               reason=f'rejected: {p.name} is read-only after '
                                                      'start (restart the node to change it)')
                values[p.name] = params.as_python(p)
                names.append(p.name)
        fill = {}
        if 'observer.tuning' in names and values['observer.tuning'] == 'manual' and \
                not values['observer.gains'] and not values['observer.gain_matrix']:
            fill = manual_gains_of(self._cfg.design)
            values.update(fill)
        try:
            cfg = build(values, strict=False)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=f'rejected: {e}')
        cert = cfg.design.certificate()
        if not cert.contracting and not cfg['observer.allow_non_contracting']:
            return SetParametersResult(
                successful=False,
                reason=f'rejected: the observer would not contract: {cert.reason}')
        self._pending = (values, cfg, cert, fill)
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, changes) -> None:
        """Apply an accepted change from the next sample on, keeping the estimate."""
        if self._pending is None:
            return
        self._values, self._cfg, self._cert, fill = self._pending
        self._pending = None
        self._reports = self._report_fields(self._cfg, self._cert)
        self.stream.reconfigure(self._cfg)
        self.get_logger().info(f'parameters changed ({", ".join(p.name for p in changes)}): '
                               f'{self._cert.reason}')
        for w in self._cfg.warnings:
            self.get_logger().warn(w)
        if fill:  # show the gains manual tuning now uses (after this callback returns)
            timer = None

            def write_back():
                timer.cancel()
                self.destroy_timer(timer)
                self.set_parameters([Parameter(k, Parameter.Type.DOUBLE_ARRAY, v)
                                     for k, v in fill.items()])
            timer = self.create_timer(0.0, write_back)

    # ------------------------------------------------------------ diagnostics
    def diagnostic_status(self) -> DiagnosticStatus:
        """Return the node's diagnostic status: certificate, rates, skips, monitor, level."""
        now = self.get_clock().now().nanoseconds * 1e-9
        period = self.stream.take_period()
        st = DiagnosticStatus(name=f'{self.get_name()}: velocity observer',
                              hardware_id=self._joint)
        values = certificate_values(self._cert) + values_of(self._reports)
        for topic in self.stream.topics:
            values.append(kv(f'rate.{topic} [Hz]', self._rx_counts[topic] / self._diag_period))
            age = now - self._last_rx[topic] if topic in self._last_rx else math.inf
            values.append(kv(f'age.{topic} [s]', age))
        e = self.estimator
        values.append(kv('samples.accepted', e.accepted))
        values.append(kv('samples.published', self.published))
        for reason, n in sorted(self.stream.counts.items()):
            values.append(kv(f'skipped.{reason}', n))
        for event, n in sorted(e.events.items()):
            values.append(kv(f'events.{event}', n))
        skipped_now = sum(n for k, n in period.items() if k != 'accepted')
        values.append(kv('skipped_last_period', skipped_now))
        mon = e.monitor
        for name, r in zip(mon.s.output_names, mon.period.last_ratio):
            values.append(kv(f'monitor.residual_ratio.{name}', r))
        values.append(kv('monitor.max_residual_ratio_last_period', mon.period.max_ratio))
        values.append(kv('monitor.inconsistent_time [s]', mon.state.inconsistent_time))
        st.values = values
        finding = inconsistency(mon.period, mon.s, self._cfg.design.estimate_load)
        mon.reset_period()
        trigger = self.stream.trigger_topic
        silent = now - self._last_rx.get(trigger, -math.inf)
        stale = self._cfg.limits.stale_timeout
        missing = [t for t in self.stream.topics if t != 'load_torque' and
                   now - self._last_rx.get(t, -math.inf) > stale]
        accepted = period.get('accepted', 0)
        if silent > stale:
            st.level = DiagnosticStatus.STALE
            st.message = (f'no {trigger} for {silent:.3g} s' if math.isfinite(silent)
                          else f'no {trigger} received yet')
            if missing:
                st.message += f'; silent inputs: {", ".join(missing)}'
        elif self._rx_counts[trigger] and not accepted:
            st.level = DiagnosticStatus.ERROR
            st.message = f'inputs arrive but no sample was usable (most often: ' \
                         f'{self._most(period)})'
            if missing:
                st.message += f'; silent inputs: {", ".join(missing)}'
        elif not self._cert.contracting or missing or skipped_now or finding:
            st.level = DiagnosticStatus.WARN
            parts = []
            if finding:
                parts.append(finding)
            if not self._cert.contracting:
                parts.append('gains do not contract (allowed by '
                             'observer.allow_non_contracting)')
            if missing:
                parts.append(f'silent inputs: {", ".join(missing)}')
            if skipped_now:
                parts.append(f'{skipped_now} samples skipped (most often: '
                             f'{self._most(period)})')
            st.message = '; '.join(parts)
        else:
            st.level = DiagnosticStatus.OK
            st.message = (f'{accepted / self._diag_period:.0f} samples/s, certified rate '
                          f'{self._cert.rate:.4g} 1/s, predicted velocity noise '
                          f'{self._cfg.prediction.velocity_std:.3g} rad/s')
        st.message = f'{LEVEL_NAMES[st.level]}: {st.message}'
        for k in self._rx_counts:
            self._rx_counts[k] = 0
        return st

    @staticmethod
    def _most(period) -> str:
        skips = {k: n for k, n in period.items() if k != 'accepted'}
        return max(skips.items(), key=lambda kv_: kv_[1])[0] if skips else '?'

    def publish_diagnostics(self) -> None:
        """Publish /diagnostics and start a new counting period."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self._pub_diag.publish(arr)


main = main_for(ObserverNode)


if __name__ == '__main__':
    main()
