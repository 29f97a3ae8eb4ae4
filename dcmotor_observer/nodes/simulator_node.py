"""The simulator node: the motor, its drive and sensors played in real time (or faster).

Publishes what the observer subscribes to, measured as a drive measures it (encoder
quantisation, current noise and outliers from sensors.*):
  joint_states      sensor_msgs/JointState  position [rad] of io.joint_name; with
                                            io.current_source: effort, effort = armature
                                            current / io.effort_scale
  armature_current  std_msgs/Float64 [A] (io.current_source: topic); field_current [A]
  armature_voltage  std_msgs/Float64 [V];  field_voltage [V] (simulator.drive: voltage)
and the truth for comparison:
  true_state        sensor_msgs/JointState  position [rad], velocity [rad/s],
                                            effort = load torque [N*m]
  true_armature_current, true_field_current   std_msgs/Float64 [A]
  /clock            rosgraph_msgs/Clock (simulator.publish_clock)
Subscribes:
  voltage_command, field_voltage_command      std_msgs/Float64 [V]: hold the input
                                              at the commanded value (voltage drive)

Every message of one sample carries the same stamp, the simulated time (from 0 with
publish_clock, else from the node clock at start). motor.* and
sensors.current_noise_std may be changed at runtime: the plant changes from the next
step on (the state is kept).
"""

from typing import Optional

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from . import params
from .conversions import SENSOR_QOS, to_stamp
from .params import StartupError
from .runner import main_for, StopFlag
from ..config import build
from ..schema import NODES
from ..simulation import PlantSimulator
from ..stream import NS

NODE = NODES['simulator']


class SimulatorNode(Node):
    """Real-time motor simulator (see the module docstring)."""

    def __init__(self, node_name: str = 'simulator', stop: Optional[StopFlag] = None,
                 **kwargs):
        """Declare the parameters and start the plant at its initial state."""
        super().__init__(node_name, **kwargs)
        cfg = params.load(self, NODE, observer=False)
        self._values = params.values(self, NODE)
        try:
            sc = cfg.scenario()
            self.sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive)
        except ValueError as e:
            raise StartupError(f'bad parameters: {e}') from e
        self.cfg = cfg
        self.sensors = cfg.sensors
        self._rng = np.random.default_rng(cfg['simulator.seed'])
        self._dt = 1.0 / cfg['simulator.rate']
        self._speed = cfg['simulator.speed']
        self._duration = cfg['simulator.duration']
        self._joint = cfg['io.joint_name']
        self._effort = cfg['io.current_source'] == 'effort'
        self._effort_scale = cfg['io.effort_scale']
        self._clock_pub = None
        if cfg['simulator.publish_clock']:
            self._clock_pub = self.create_publisher(ClockMsg, '/clock', 10)
            self._origin_ns = 0
        else:
            self._origin_ns = self.get_clock().now().nanoseconds
        qos = SENSOR_QOS
        plant = self.sim.plant
        self._voltages = list(plant.input_names) if sc.drive.mode == 'voltage' else []
        self._currents = [n for n in ('armature_current', 'field_current')
                          if n in plant.state_names]
        self._scalars = self._voltages + [n for n in self._currents
                                          if not (self._effort and n == 'armature_current')]
        self._pub = {n: self.create_publisher(Float64, n, qos) for n in self._scalars}
        self._pub_joint = self.create_publisher(JointState, 'joint_states', qos)
        self._pub_true = self.create_publisher(JointState, 'true_state', qos)
        self._pub_true_i = {n: self.create_publisher(Float64, f'true_{n}', qos)
                            for n in self._currents}
        for topic, name in (('voltage_command', 'armature_voltage'),
                            ('field_voltage_command', 'field_voltage')):
            if name in self._voltages:
                self.create_subscription(Float64, topic,
                                         lambda m, n=name: self._command(n, m.data), 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait = cfg['simulator.wait_for_subscriber']
        self._wait_truth = cfg['simulator.wait_for_truth_subscriber']
        self._start = None
        self._k = 0
        self.finished = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # the timer runs on the steady clock (the simulator is the source of sim time)
        period = max(self._dt / self._speed, 1e-3)
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self.get_logger().info(
            f'{cfg.motor.kind} motor, {sc.drive.mode} drive, at {cfg["simulator.rate"]:g} Hz, '
            f'speed x{self._speed:g}{", publishing /clock" if self._clock_pub else ""}')

    def _command(self, name: str, value: float) -> None:
        try:
            self.sim.command(name, value)
        except ValueError as e:  # a NaN command: refused, the node runs on
            self.get_logger().warn(str(e))

    def _on_set_parameters(self, changes) -> SetParametersResult:
        """Apply motor.* and sensors.current_noise_std at once; refuse the read-only rest."""
        values = dict(self._values)
        for p in changes:
            if not NODE.takes_at_runtime(p.name):
                return SetParametersResult(successful=False,
                                           reason=f'rejected: {p.name} is read-only after '
                                                  'start (restart the simulator to change it)')
            values[p.name] = params.as_python(p)
        try:
            cfg = build(values, observer=False, strict=False)
            plant = cfg.plant()
            self.sim.set_plant(plant)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=f'rejected: {e}')
        self._values, self.cfg, self.sensors = values, cfg, cfg.sensors
        return SetParametersResult(successful=True)

    def _tick(self) -> None:
        now = self._steady.now().nanoseconds
        if self._start is None:
            trigger = self._pub_joint.get_subscription_count() or (
                'armature_current' in self._pub and
                self._pub['armature_current'].get_subscription_count())
            if self._wait and not trigger:
                return  # nobody listens yet: do not let time run
            if self._wait_truth and not self._pub_true.get_subscription_count():
                return  # a monitor of the truth (the demo) has not matched yet
            self._start = now
        target = (now - self._start) / NS * self._speed
        while self._k * self._dt <= target + 1e-12:
            t = self._k * self._dt
            if self._duration and t > self._duration + 1e-12:
                self.finished = True
                self._timer.cancel()
                self.get_logger().info(f'simulation finished at t = {t - self._dt:.6g} s')
                return
            x = self.sim.step(t) if self._k else self.sim.x.copy()
            self._publish(t, x)
            self._k += 1

    def _publish(self, t: float, x: np.ndarray) -> None:
        ns = self._origin_ns + int(round(t * NS))
        stamp = to_stamp(ns)
        if self._clock_pub is not None:
            self._clock_pub.publish(ClockMsg(clock=stamp))
        names = self.sim.plant.state_names
        true = {n: float(x[names.index(n)]) for n in ['position'] + self._currents}
        meas = {k: float(v) for k, v in self.sensors.measure(true, self._rng).items()}
        self.sim.control(t, meas['position'], self._dt)
        if self._voltages:
            u = self.sim.input_values(t)[0]
            for i, n in enumerate(self._voltages):
                self._pub[n].publish(Float64(data=float(u[i])))
        # held inputs first, then the trigger, so one sample's values arrive together
        for n in self._currents:
            if n in self._pub:
                self._pub[n].publish(Float64(data=meas[n]))
        js = JointState()
        js.header.stamp = stamp
        js.name = [self._joint]
        js.position = [meas['position']]
        if self._effort:
            js.effort = [meas['armature_current'] / self._effort_scale]
        self._pub_joint.publish(js)
        tr = JointState()
        tr.header.stamp = stamp
        tr.name = [self._joint]
        tr.position = [float(x[0])]
        tr.velocity = [float(x[-1])]
        tr.effort = [float(self.sim.load(t))]
        self._pub_true.publish(tr)
        for n in self._currents:
            self._pub_true_i[n].publish(Float64(data=true[n]))


main = main_for(SimulatorNode)


if __name__ == '__main__':
    main()
