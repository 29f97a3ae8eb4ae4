# Series DC motor (the paper's Example 2, eq. (27)-(31)), log-current coordinates.
# Source: the public Simulink re-implementation of Chiasson and Mehta (IEEE TIE 45(1),
# 1998), github Vinayak710/Nonlinear-Control-of-a-Series-DC-Motor-Simulink-Implementation,
# DC_motor_var.mat: R = Rt + Rw = 7.2 ohm, L = Lt + Lw = 0.917 H, K = Km*Lw = 0.1236 N*m/A^2
# (torque K i^2), J = 7.046e-4 kg*m^2, Bv = 0.004 N*m*s. The source gives only the sums
# R and L, which are all the series model uses, so they stand in the armature fields.
# Caveat from the source: L may be a transcription of 0.0917 H.
/**:
  ros__parameters:
    motor:
      type: series
      armature_resistance: 7.2      # Rt + Rw [ohm]
      armature_inductance: 0.917    # Lt + Lw [H]
      field_resistance: 0.0
      field_inductance: 0.0
      mutual_inductance: 0.1236     # Km*Lw [H] = [N*m/A^2]
      torque_constant: 0.0
      inertia: 7.046e-4             # J [kg*m^2]
      viscous_friction: 0.004       # Bv [N*m*s/rad]
    observer:
      model: full
      tuning: paper                 # Example 2: g11 = g22 = 200 (eq. (31))
      sample_period: 0.001
    limits:
      min_abs_current: 0.001        # [A]: ln|i| is guarded near i = 0
    sensors:
      typical_current: 2.0        # [A]: about the RMS armature current of the runs
      encoder_counts_per_rev: 4096
      current_noise_std: 0.005       # [A]
    simulator:
      rate: 1000.0
      initial_armature_current: 0.5
      initial_velocity: 20.0
      voltage:
        profile: step
        offset: 20.0
        amplitude: 20.0
        step_time: 1.0
