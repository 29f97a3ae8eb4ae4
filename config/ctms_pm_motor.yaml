# Permanent-magnet DC motor, armature controlled (the paper's Example 1, eq. (21)-(26)).
# Source: University of Michigan "Control Tutorials for MATLAB and Simulink",
# DC Motor Speed: System Modeling (open-loop poles -2 and -10). A classroom motor.
# The torque constant K = Km*Lw*iw is given directly (permanent magnet).
# One file for both nodes: '/**' applies to the observer and the simulator alike.
/**:
  ros__parameters:
    motor:
      type: armature
      armature_resistance: 1.0      # Rt [ohm]
      armature_inductance: 0.5      # Lt [H]
      torque_constant: 0.01         # K [N*m/A] = [V*s/rad]
      inertia: 0.01                 # J [kg*m^2]
      viscous_friction: 0.1         # Bv [N*m*s/rad]
    observer:
      model: full
      tuning: paper                 # Example 1: g11 = 1000, g22 = 0 (eq. (26))
      certificate_norm: spectral
      sample_period: 0.001          # [s]
    io:
      joint_name: motor_joint
    sensors:
      typical_current: 6.0        # [A]: about the RMS armature current of the runs
      encoder_counts_per_rev: 4096
      current_noise_std: 0.001      # [A]
    simulator:
      rate: 1000.0                  # [Hz]
      initial_velocity: 1.0         # [rad/s]: spinning when the observer starts (it assumes 0)
      voltage:
        profile: square             # +-12 V at 0.5 Hz
        offset: 0.0
        amplitude: 12.0
        frequency: 0.5
