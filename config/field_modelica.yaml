# Separately excited DC motor under field control, sensorless (the paper's Example 3,
# eq. (32)-(41)): both currents measured, no position; s1 = it / iw.
# Source: Modelica Standard Library DcElectricalExcitedData (BSD-3-Clause), as in
# modelica_separately_excited.yaml, with the same chosen Bv.
# Gains: Example 3's closed form (docs/derivations.md): g11 = b1 - a1 + c2 + 2|a2| gives a double
# real eigenvalue at -(c2 + |a2|) = -424.4 1/s; g22 puts the third one there too.
/**:
  ros__parameters:
    motor:
      type: field
      armature_resistance: 0.05     # Rt [ohm]
      armature_inductance: 0.0015   # Lt [H]
      field_resistance: 100.0       # Rw [ohm]
      field_inductance: 1.0         # Lw [H]
      mutual_inductance: 0.6366     # Km*Lw [H]
      torque_constant: 0.0
      inertia: 0.15                 # J [kg*m^2]
      viscous_friction: 0.004266    # Bv [N*m*s/rad] (chosen, see above)
    observer:
      model: full
      tuning: closed_form
      sample_period: 0.001
    limits:
      min_abs_current: 0.01         # [A]: s1 = it / iw is guarded near iw = 0
    io:
      # the armature current comes as the effort of the (stamped) JointState, so every
      # sample carries its measurement time; the field current (slow) on its own topic
      current_source: effort
    sensors:
      typical_current: 40.0        # [A]: about the RMS armature current of the runs
      typical_field_current: 1.0    # [A]
      encoder_counts_per_rev: 4096
      current_noise_std: 0.05       # [A]
    simulator:
      rate: 1000.0
      initial_velocity: 100.0
      voltage:
        profile: constant
        offset: 100.0               # armature voltage [V]
      field_voltage:
        profile: sine               # field weakening: 100 V +- 20 V at 0.5 Hz
        offset: 100.0
        amplitude: 20.0
        frequency: 0.5
