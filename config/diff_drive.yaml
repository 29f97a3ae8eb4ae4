# A two-wheel differential-drive base: two small permanent-magnet servos (the motor data of
# small_servo.yaml) on velocity-controlled drives, one node for both wheels. The drive
# reports position and current in one sensor_msgs/JointState (effort = current [A], as
# ros2_control's joint_state_broadcaster publishes it), no voltage. Shared values stand at
# the top; each wheel's section gives what differs (here the right wheel's gearbox makes it
# a little heavier, and the simulated base turns, so the wheels run different profiles).
/**:
  ros__parameters:
    io:
      joint_names: [left_wheel_joint, right_wheel_joint]
      current_source: effort
      effort_scale: 1.0                 # [A per unit of effort]: the drive reports amperes
    motor:
      type: armature
      armature_resistance: 1.2          # Rt [ohm] (simulator only)
      armature_inductance: 0.001        # Lt [H] (simulator only)
      torque_constant: 0.039            # K [N*m/A]
      inertia: 1.0e-4                   # J [kg*m^2]
      viscous_friction: 6.0e-5          # Bv [N*m*s/rad]
      coulomb_friction_positive: 0.035  # [N*m]
      coulomb_friction_negative: 0.030  # [N*m]
      static_friction: 0.045            # [N*m]
    observer:
      model: current_filtered
      estimate_load: true
      tuning: auto
      certificate_norm: lyapunov
      max_peak: 10.0
      min_rate: 1.0                     # [1/s]
      sample_period: 0.001              # [s]
    sensors:
      encoder_counts_per_rev: 10000
      current_noise_std: 0.45           # [A]
      typical_current: 1.0              # [A]
      current_outlier_probability: 0.003
      current_outlier_std: 3.0          # [A]
    model_noise:
      torque_rate: 0.02                 # [N*m/sqrt(s)]
      current_rate: 0.5                 # [A/sqrt(s)]
    limits:
      current_outlier_threshold: 5.0
    simulator:
      rate: 1000.0                      # [Hz]
      drive: velocity
      current_loop_time_constant: 3.0e-4
      velocity_loop_bandwidth: 190.0    # [rad/s]
      max_current: 4.0                  # [A]
      velocity:
        profile: smooth_square
        amplitude: 20.0                 # [rad/s]
        frequency: 0.25                 # [Hz]
    right_wheel_joint:
      motor:
        inertia: 1.1e-4                 # [kg*m^2]
      simulator:
        velocity:
          offset: 5.0                   # [rad/s]: the base turns
