# The CTMS permanent-magnet motor (see ctms_pm_motor.yaml) on a current-controlled drive:
# only position and current are measured, no voltage. The measured current drives the
# mechanics: theta' = omega, omega' = (K/J) i - (Bv/J) omega - tau; output theta.
# Gain G = [g1, 1]^T, the analogue of (26): A - GC = [[-g1, 1], [-1, d]], Q = diag(-g1, d).
/**:
  ros__parameters:
    motor:
      type: armature
      armature_resistance: 1.0      # Rt [ohm] (used by the simulator only)
      armature_inductance: 0.5      # Lt [H] (simulator only)
      torque_constant: 0.01         # K [N*m/A]
      inertia: 0.01                 # J [kg*m^2]
      viscous_friction: 0.1         # Bv [N*m*s/rad]
    observer:
      model: current_fed
      tuning: manual
      gains: [1000.0]               # g1 [1/s]
      sample_period: 0.001
    sensors:
      typical_current: 6.0        # [A]: about the RMS armature current of the runs
      encoder_counts_per_rev: 4096
      current_noise_std: 0.001       # [A]
    simulator:
      rate: 1000.0
      initial_velocity: 1.0
      voltage:
        profile: square
        amplitude: 12.0
        frequency: 0.5
