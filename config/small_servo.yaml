# A small permanent-magnet servo on a velocity-controlled drive that reports position and
# current but no voltage, as hard as the real drives it stands for.
# Not one catalogue motor: the values are those measured on recordings of real servo
# drives (issues "Real motors" and "Real recordings"): J about 1e-4 kg*m^2, K/J about 390
# 1/(A*s^2), Coulomb friction 0.03 to 0.04 N*m that differs by direction by about 25 %, a
# 10,000-count encoder at 1 kHz, current noise of sigma 0.45 A with outliers of several A
# and a negative lag-1 correlation, a broadband torque the model does not have (about
# 10 % of the Coulomb friction, 30-40 rad/s^2 per unit inertia in a 20 Hz band), and a run
# that turns one way only at 50 to 250 rad/s, stamped by a driver when it reads (20 us of
# jitter on a steady 1 kHz). R and L only matter to the simulated current
# loop's plant and cannot be identified without a voltage.
# The observer section is what `identify` writes for such a recording: current_filtered
# (the current as a noisy torque measurement, weighed against the position), a load
# state for the friction and load, auto tuning certified in a P-norm.
/**:
  ros__parameters:
    motor:
      type: armature
      armature_resistance: 1.2          # Rt [ohm] (simulator only)
      armature_inductance: 0.001        # Lt [H] (simulator only)
      torque_constant: 0.039            # K [N*m/A]
      inertia: 1.0e-4                   # J [kg*m^2]
      viscous_friction: 6.0e-5          # Bv [N*m*s/rad]: Bv/J = 0.6 1/s
      coulomb_friction_positive: 0.035  # [N*m]
      coulomb_friction_negative: 0.026  # [N*m]: 25 % less than forward
      static_friction: 0.045            # breakaway at rest [N*m]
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
      current_noise_correlation: -0.1   # lag-1 (simulator)
      typical_current: 1.0              # [A]
      current_outlier_probability: 0.003
      current_outlier_std: 3.0          # [A]
    model_noise:
      torque_rate: 0.02                 # [N*m/sqrt(s)]: friction and load changes
      current_rate: 0.5                 # [A/sqrt(s)]: how the drive's current wanders
      torque_noise: 0.0005              # [N*m*sqrt(s)]: the broadband torque
    limits:
      current_outlier_threshold: 5.0    # x current_noise_std from the median of 7
      clock: regular                    # the drive samples at 1 kHz; its stamps jitter
    simulator:
      rate: 1000.0                      # [Hz]
      drive: velocity
      current_loop_time_constant: 3.0e-4
      velocity_loop_bandwidth: 190.0    # [rad/s]
      max_current: 4.0                  # [A]
      disturbance_std: 0.007            # [N*m] RMS, broadband (50 Hz corner)
      disturbance_bandwidth: 50.0       # [Hz]
      stamp_jitter: 2.0e-5              # [s]: the driver stamps when it reads
      velocity:
        profile: sine                   # one way only: 150 +- 100 rad/s at 0.25 Hz
        offset: 150.0
        amplitude: 100.0
        frequency: 0.25
      load:
        profile: step                   # an unmodelled load of 20 mN*m from t = 3 s
        amplitude: 0.02
        step_time: 3.0
