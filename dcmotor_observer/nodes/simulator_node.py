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

"""The simulator node: motors, their drives and sensors played in real time (or faster).

One joint (``io.joint_name``) or many (``io.joint_names``, each with its own motor,
drive and sensors, see :mod:`dcmotor_observer.params.joints`). Publishes what the observer
subscribes to, measured as a drive measures it (encoder quantisation, current noise and
outliers from sensors.*):
  joint_states      sensor_msgs/JointState  position [rad] of every joint; with
                                            io.current_source: effort, effort = armature
                                            current / io.effort_scale
  armature_current  std_msgs/Float64 [A] (io.current_source: topic); field_current [A]
  armature_voltage  std_msgs/Float64 [V];  field_voltage [V] (simulator.drive: voltage)
and the truth for comparison:
  true_state        sensor_msgs/JointState  position [rad], velocity [rad/s],
                                            effort = load torque [N*m], every joint
  true_armature_current, true_field_current   std_msgs/Float64 [A]
  /clock            rosgraph_msgs/Clock (simulator.publish_clock)
Subscribes:
  voltage_command, field_voltage_command      std_msgs/Float64 [V]: hold the input
                                              at the commanded value (voltage drive)
With many joints the Float64 topics are per joint: <joint>/armature_current, ...

Every message of one sample carries the same stamp, the simulated time (from 0 with
publish_clock, else from the node clock at start; with publish_clock the sample at 0 is
not published: a zero stamp means "not stamped"). motor.* and
sensors.current_noise_std (many joints: <joint>.motor.*, ...) may be changed at
runtime: the plant changes from the next step on (the state is kept).
"""

import math
from typing import Dict, List, Optional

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
from ..estimation.stream import NS
from ..params.config import build, Config
from ..params.joints import joint_values, split_name
from ..params.schema import NODES, per_joint
from ..sim.simulation import PlantSimulator

NODE = NODES['simulator']


MAX_PER_TICK = 50  # samples one timer call publishes at most (4 periods' worth if more)


class SimJoint:
    """One simulated joint: plant, drive, sensors, noise generator and its own topics."""

    def __init__(self, node: Node, joint: str, cfg: Config, index: int, multi: bool):
        """Build the plant at its initial state and the joint's own publishers."""
        self.joint, self.cfg, self.sensors = joint, cfg, cfg.sensors
        seed = cfg['simulator.seed']
        # joints that share a seed still get noise of their own
        seed = [seed, index] if multi else seed
        try:
            sc = cfg.scenario()
            self.sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive,
                                      disturbance=sc.disturbance, seed=seed)
        except ValueError as e:
            where = f'joint {joint}: ' if multi else ''
            raise StartupError(f'bad parameters: {where}{e}') from e
        self.rng = np.random.default_rng(seed)
        self.memory: dict = {}  # the sensors' state: coloured current noise
        self.effort = cfg['io.current_source'] == 'effort'
        self.effort_scale = cfg['io.effort_scale']
        self.drive = sc.drive.mode
        prefix = f'{joint}/' if multi else ''
        plant = self.sim.plant
        self.voltages = list(plant.input_names) if sc.drive.mode == 'voltage' else []
        self.currents = [n for n in ('armature_current', 'field_current')
                         if n in plant.state_names]
        scalars = self.voltages + [n for n in self.currents
                                   if not (self.effort and n == 'armature_current')]
        qos = SENSOR_QOS
        self.pub = {n: node.create_publisher(Float64, prefix + n, qos) for n in scalars}
        self.pub_true_i = {n: node.create_publisher(Float64, f'{prefix}true_{n}', qos)
                           for n in self.currents}
        for topic, name in (('voltage_command', 'armature_voltage'),
                            ('field_voltage_command', 'field_voltage')):
            if name in self.voltages:
                node.create_subscription(Float64, prefix + topic,
                                         lambda m, n=name: self._command(node, n, m.data), 10)

    def _command(self, node: Node, name: str, value: float) -> None:
        try:
            self.sim.command(name, value)
        except ValueError as e:  # a NaN command: refused, the node runs on
            node.get_logger().warn(f'{self.joint}: {e}')

    def sample(self, k: int, t: float, dt: float):
        """Step to t (sample k) and return (measured, true state, load [N*m])."""
        x = self.sim.step(t) if k else self.sim.x.copy()
        names = self.sim.plant.state_names
        true = {n: float(x[names.index(n)]) for n in ['position'] + self.currents}
        meas = {n: float(v) for n, v in self.sensors.measure(true, self.rng,
                                                             self.memory).items()}
        self.sim.control(t, meas['position'], dt)
        return meas, true, x, float(self.sim.load(t))

    def publish_held(self, t: float, meas: Dict[str, float]) -> None:
        """Publish the joint's Float64 measurements (before the JointState that triggers)."""
        if self.voltages:
            u = self.sim.input_values(t)[0]
            for i, n in enumerate(self.voltages):
                self.pub[n].publish(Float64(data=float(u[i])))
        for n in self.currents:
            if n in self.pub:
                self.pub[n].publish(Float64(data=meas[n]))

    def publish_true_currents(self, true: Dict[str, float]) -> None:
        """Publish the joint's true currents."""
        for n in self.currents:
            self.pub_true_i[n].publish(Float64(data=true[n]))


class SimulatorNode(Node):
    """Real-time motor simulator (see the module docstring)."""

    def __init__(self, node_name: str = 'simulator', stop: Optional[StopFlag] = None,
                 **kwargs):
        """Declare the parameters and start every plant at its initial state."""
        super().__init__(node_name, **kwargs)
        configs = params.load_joints(self, NODE, observer=False)
        self._values = params.values(self, NODE)
        self.multi = len(configs) > 1 or bool(self._values['io.joint_names'])
        self.joints: List[SimJoint] = [SimJoint(self, j, cfg, i, self.multi)
                                       for i, (j, cfg) in enumerate(configs.items())]
        first = self.joints[0]
        self.sim, self.cfg = first.sim, first.cfg  # one joint
        cfg = first.cfg
        self._names = [sj.joint for sj in self.joints]
        self._effort = any(sj.effort for sj in self.joints)
        self._dt = 1.0 / cfg['simulator.rate']
        self._jitter = cfg['simulator.stamp_jitter']
        self._jitter_rng = np.random.default_rng([cfg['simulator.seed'], 104729])
        self._speed = cfg['simulator.speed']
        self._duration = cfg['simulator.duration']
        self._clock_pub = None
        if cfg['simulator.publish_clock']:
            self._clock_pub = self.create_publisher(ClockMsg, '/clock', 10)
            self._origin_ns = 0
        else:
            self._origin_ns = self.get_clock().now().nanoseconds
        qos = SENSOR_QOS
        self._pub_joint = self.create_publisher(JointState, 'joint_states', qos)
        self._pub_true = self.create_publisher(JointState, 'true_state', qos)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait = cfg['simulator.wait_for_subscriber']
        self._wait_truth = cfg['simulator.wait_for_truth_subscriber']
        self._start = None
        self._k = 0
        self.finished = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # the timer runs on the steady clock (the simulator is the source of sim time)
        period = max(self._dt / self._speed, 1e-3)
        self._per_tick = max(MAX_PER_TICK, 4 * math.ceil(period * self._speed / self._dt))
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        kinds = ', '.join(f'{sj.joint}: {sj.cfg.motor.kind} motor, {sj.drive} drive'
                          for sj in self.joints) if self.multi else \
            f'{cfg.motor.kind} motor, {first.drive} drive'
        self.get_logger().info(
            f'{kinds}, at {cfg["simulator.rate"]:g} Hz, speed x{self._speed:g}'
            f'{", publishing /clock" if self._clock_pub else ""}')

    def _on_set_parameters(self, changes) -> SetParametersResult:
        """Apply motor.* and sensors.current_noise_std at once; refuse the read-only rest."""
        changes = [p for p in changes if not params.unchanged(p, self._values)]
        if not changes:  # the values in use (ros2 param load of a dump): nothing to do
            return SetParametersResult(successful=True)
        values = dict(self._values)
        touched = set()
        for p in changes:
            split = split_name(p.name, self._names) if self.multi else None
            joint, base = split if split else (None, p.name)
            shared_of_many = self.multi and joint is None and per_joint(base)
            if not NODE.takes_at_runtime(base) or shared_of_many:
                why = 'set it per joint' if shared_of_many and NODE.takes_at_runtime(base) \
                    else 'restart the simulator to change it'
                return SetParametersResult(successful=False,
                                           reason=f'rejected: {p.name} is read-only after '
                                                  f'start ({why})')
            values[p.name] = params.as_python(p)
            touched.add(joint)
        new = {}
        for sj in self.joints:
            if not (None in touched or sj.joint in touched):
                continue
            try:
                cfg = build(joint_values(values, sj.joint), observer=False, strict=False)
                new[sj.joint] = (cfg, cfg.plant())
            except ValueError as e:
                where = f'joint {sj.joint}: ' if self.multi else ''
                return SetParametersResult(successful=False, reason=f'rejected: {where}{e}')
        for sj in self.joints:
            if sj.joint in new:
                cfg, plant = new[sj.joint]
                sj.sim.set_plant(plant)
                sj.cfg, sj.sensors = cfg, cfg.sensors
        self._values = values
        self.cfg = self.joints[0].cfg
        return SetParametersResult(successful=True)

    def _tick(self) -> None:
        now = self._steady.now().nanoseconds
        if self._start is None:
            trigger = self._pub_joint.get_subscription_count() or any(
                'armature_current' in sj.pub and
                sj.pub['armature_current'].get_subscription_count() for sj in self.joints)
            if self._wait and not trigger:
                return  # nobody listens yet: do not let time run
            if self._wait_truth and not self._pub_true.get_subscription_count():
                return  # a monitor of the truth (the demo) has not matched yet
            self._start = now
        target = (now - self._start) / NS * self._speed
        # at most MAX_PER_TICK samples per call: a simulator that has fallen behind (a
        # loaded machine) catches up in steps, and its executor's other callbacks run
        # between them, instead of one burst that starves them
        target = min(target, (self._k + self._per_tick - 1) * self._dt)
        while self._k * self._dt <= target + 1e-12:
            t = self._k * self._dt
            if self._duration and t > self._duration + 1e-12:
                self.finished = True
                self._timer.cancel()
                self.get_logger().info(f'simulation finished at t = {t - self._dt:.6g} s')
                return
            self._publish(t)
            self._k += 1

    def _publish(self, t: float) -> None:
        ns = self._origin_ns + int(round(t * NS))
        if self._clock_pub is not None:
            self._clock_pub.publish(ClockMsg(clock=to_stamp(ns)))
        if self._jitter > 0 and ns:  # the driver stamps when it reads: the stamp moves
            ns += int(round(float(np.clip(self._jitter_rng.normal(0.0, self._jitter),
                                          -0.45 * self._dt, 0.45 * self._dt)) * NS))
        stamp = to_stamp(ns)
        samples = [sj.sample(self._k, t, self._dt) for sj in self.joints]
        if ns == 0:
            # a zero stamp means "not stamped" in ROS (the observer then takes the receive
            # time, which on a busy machine lies after the next samples' stamps): the
            # sample at sim time 0 is simulated but not published
            return
        # held inputs first, then the trigger, so one sample's values arrive together
        for sj, (meas, _, _, _) in zip(self.joints, samples):
            sj.publish_held(t, meas)
        js = JointState()
        js.header.stamp = stamp
        js.name = self._names
        js.position = [s[0]['position'] for s in samples]
        if self._effort:
            js.effort = [s[0]['armature_current'] / sj.effort_scale
                         for sj, s in zip(self.joints, samples)]
        self._pub_joint.publish(js)
        tr = JointState()
        tr.header.stamp = stamp
        tr.name = self._names
        tr.position = [float(s[2][0]) for s in samples]
        tr.velocity = [float(s[2][-1]) for s in samples]
        tr.effort = [s[3] for s in samples]
        self._pub_true.publish(tr)
        for sj, (_, true, _, _) in zip(self.joints, samples):
            sj.publish_true_currents(true)


main = main_for(SimulatorNode)


if __name__ == '__main__':
    main()
