"""The simulator node: the motor's nonlinear model played in real time (or faster).

Publishes what the observer subscribes to, measured as a drive measures it
(encoder quantisation, current noise from parameters):
  joint_states      sensor_msgs/JointState  position [rad] of io.joint_name
  armature_current  std_msgs/Float64 [A];  field_current [A] (field motor)
  armature_voltage  std_msgs/Float64 [V];  field_voltage [V] (field motor)
and the truth for comparison:
  true_state        sensor_msgs/JointState  position [rad], velocity [rad/s],
                                            effort = load torque [N*m]
  true_armature_current, true_field_current   std_msgs/Float64 [A]
  /clock            rosgraph_msgs/Clock (simulator.publish_clock)
Subscribes:
  voltage_command, field_voltage_command      std_msgs/Float64 [V]: hold the input
                                              at the commanded value (else the profile)

Every message of one sample carries the same stamp, the simulated time
(from 0 with publish_clock, else from the node clock at start).
"""

import sys

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from . import params
from .conversions import NS, SENSOR_QOS, to_stamp
from .observer_node import run
from .params import StartupError
from ..simulation import PlantSimulator

PREFIXES = ('motor.', 'simulator.', 'io.')


class SimulatorNode(Node):
    """Real-time motor simulator (see the module docstring)."""

    def __init__(self, node_name: str = 'simulator', **kwargs):
        """Declare the parameters and start the plant at its initial state."""
        super().__init__(node_name, **kwargs)
        cfg = params.load(self, PREFIXES, observer=False)
        try:
            self.sim = PlantSimulator(cfg.plant(), cfg.plant_initial_state(),
                                      cfg.plant_inputs(), cfg.profile('simulator.load'))
            self.sensors = cfg.sensors()
        except ValueError as e:
            raise StartupError(f'bad parameters: {e}') from e
        self.cfg = cfg
        self._rng = np.random.default_rng(cfg['simulator.seed'])
        self._dt = 1.0 / cfg['simulator.rate']
        self._speed = cfg['simulator.speed']
        self._duration = cfg['simulator.duration']
        self._joint = cfg['io.joint_name']
        self._clock_pub = None
        if cfg['simulator.publish_clock']:
            self._clock_pub = self.create_publisher(ClockMsg, '/clock', 10)
            self._origin_ns = 0
        else:
            self._origin_ns = self.get_clock().now().nanoseconds
        qos = SENSOR_QOS
        self._inputs = self.sim.plant.input_names
        self._measured = [n for n in ('armature_current', 'field_current')
                          if n in self.sim.plant.state_names]
        self._pub = {n: self.create_publisher(Float64, n, qos)
                     for n in self._measured + list(self._inputs)}
        # armature_current is measured by every motor: the field motor's trigger
        self._pub_joint = self.create_publisher(JointState, 'joint_states', qos)
        self._pub_true = self.create_publisher(JointState, 'true_state', qos)
        self._pub_true_i = {n: self.create_publisher(Float64, f'true_{n}', qos)
                            for n in self._measured}
        for topic, name in (('voltage_command', 'armature_voltage'),
                            ('field_voltage_command', 'field_voltage')):
            if name in self._inputs:
                self.create_subscription(
                    Float64, topic, lambda m, n=name: self.sim.command(n, m.data), 10)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait = cfg['simulator.wait_for_subscriber']
        self._wait_truth = cfg['simulator.wait_for_truth_subscriber']
        self._start = None
        self._k = 0
        self.finished = False
        # the timer runs on the steady clock (the simulator is the source of sim time)
        period = max(self._dt / self._speed, 1e-3)
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self.get_logger().info(
            f'{cfg.motor.kind} motor at {cfg["simulator.rate"]:g} Hz, speed x{self._speed:g}'
            f'{", publishing /clock" if self._clock_pub else ""}')

    def _tick(self) -> None:
        now = self._steady.now().nanoseconds
        if self._start is None:
            if self._wait and not (self._pub_joint.get_subscription_count() or
                                   self._pub['armature_current'].get_subscription_count()):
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
            x = self.sim.step_rk4(t) if self._k else self.sim.x.copy()
            self._publish(t, x)
            self._k += 1

    def _publish(self, t: float, x: np.ndarray) -> None:
        ns = self._origin_ns + int(round(t * NS))
        stamp = to_stamp(ns)
        if self._clock_pub is not None:
            self._clock_pub.publish(ClockMsg(clock=stamp))
        names = self.sim.plant.state_names
        true = {n: np.array([x[i]]) for i, n in enumerate(names)}
        u = self.sim.input_values(t)[0]
        meas = self.sensors.measure(true, self._rng)
        # held inputs first, then the trigger, so one sample's values arrive together
        for i, n in enumerate(self._inputs):
            self._pub[n].publish(Float64(data=float(u[i])))
        for n in self._measured:
            self._pub[n].publish(Float64(data=float(meas[n][0])))
        js = JointState()
        js.header.stamp = stamp
        js.name = [self._joint]
        js.position = [float(meas['position'][0])]
        self._pub_joint.publish(js)
        tr = JointState()
        tr.header.stamp = stamp
        tr.name = [self._joint]
        tr.position = [float(x[0])]
        tr.velocity = [float(x[-1])]
        tr.effort = [float(self.sim.load(t))]
        self._pub_true.publish(tr)
        for n in self._measured:
            self._pub_true_i[n].publish(Float64(data=float(true[n][0])))


def main(argv=None) -> None:
    """Entry point of ``ros2 run dcmotor_observer simulator``."""
    sys.exit(run(SimulatorNode, argv))


if __name__ == '__main__':
    main()
