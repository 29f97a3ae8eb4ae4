# Separately excited DC motor, armature controlled at constant field (Example 1, eq. (21)).
# Source: Modelica Standard Library, Electrical.Machines.Utilities.ParameterRecords.
# DcElectricalExcitedData (BSD-3-Clause): nominal 100 V, 100 A, 1425 rpm, iw = 1 A,
# 63.66 N*m; Km*Lw = 0.6366 H derived from the nominal point.
# Friction is off in Modelica; we choose Bv = 0.004266 N*m*s/rad, i.e. 1 % of nominal
# torque (0.6366 N*m) at nominal speed (149.2 rad/s). With so little friction the
# spectral-norm certificate's rate is capped at Bv/J = 0.0284 1/s (docs/derivations.md): the error
# never grows, while the eigenvalues decay at about 16.5 1/s.
/**:
  ros__parameters:
    motor:
      type: armature
      armature_resistance: 0.05     # Rt [ohm]
      armature_inductance: 0.0015   # Lt [H]
      field_resistance: 100.0       # Rw [ohm]
      field_inductance: 1.0         # Lw [H]
      mutual_inductance: 0.6366     # Km*Lw [H]
      field_current: 1.0            # iw [A]  -> K = 0.6366 N*m/A
      torque_constant: 0.0          # 0: use mutual_inductance * field_current
      inertia: 0.15                 # J [kg*m^2]
      viscous_friction: 0.004266    # Bv [N*m*s/rad] (our choice, see above)
    observer:
      model: full
      tuning: paper                 # g11 = 1000, g22 = 0
      sample_period: 0.001
    sensors:
      typical_current: 100.0        # [A]: about the RMS armature current of the runs
      encoder_counts_per_rev: 4096
      current_noise_std: 0.05       # [A]
    simulator:
      rate: 1000.0
      initial_velocity: 10.0
      voltage:
        profile: step               # 100 V nominal from t = 0.0
        offset: 0.0
        amplitude: 100.0
        step_time: 0.0
