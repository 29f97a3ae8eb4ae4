# A six-joint arm, one node for all joints: small permanent-magnet servos (the motor data of
# small_servo.yaml) behind gearboxes on velocity-controlled drives that report position and
# current in one sensor_msgs/JointState (effort = current [A]), no voltage. The reflected
# inertia grows towards the base (J at the motor shaft: the rotor's 1e-4 kg*m^2 plus the
# link's through the gearbox); shared values stand at the top, each joint's section gives
# what differs. The simulated joints move back and forth at different speeds.
/**:
  ros__parameters:
    io:
      joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
                    wrist_2_joint, wrist_3_joint]
      current_source: effort
      effort_scale: 1.0                 # [A per unit of effort]
    motor:
      type: armature
      armature_resistance: 1.2          # Rt [ohm] (simulator only)
      armature_inductance: 0.001        # Lt [H] (simulator only)
      torque_constant: 0.039            # K [N*m/A]
      inertia: 1.0e-4                   # J [kg*m^2] (the wrists)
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
        amplitude: 25.0                 # [rad/s]
        frequency: 0.4                  # [Hz]
    shoulder_pan_joint:
      motor:
        inertia: 3.0e-4
      simulator:
        velocity_loop_bandwidth: 120.0
        velocity:
          amplitude: 15.0
          frequency: 0.2
    shoulder_lift_joint:
      motor:
        inertia: 3.0e-4
      simulator:
        velocity_loop_bandwidth: 120.0
        velocity:
          amplitude: 15.0
          frequency: 0.25
    elbow_joint:
      motor:
        inertia: 2.0e-4
      simulator:
        velocity:
          amplitude: 20.0
          frequency: 0.3
