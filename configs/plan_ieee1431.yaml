# The full test plan, in the manner of IEEE Std 1431-2004 (Coriolis vibratory gyros): every
# value here is the default `gyro characterize` uses without --plan. Each run is the
# scenario's own gyroscope; the plan replaces only the rate after the start-up period, the
# duration and the windows. About 5 minutes on two cores for the paper's case.
name: ieee1431
startup_s: null          # s; null: the scenario's rate.start_s (its observer's start-up)
settle_s: 1.0            # s after the plan's rate begins, before a window opens: the observer's transient after the step
scale_factor:            # output angle / table angle, constant rates of both signs
  enabled: true
  rates_dps: [10.0, 30.0, 100.0, 300.0, 1000.0]
  turns: 1.0             # full turns of the table per run, at least
  min_window_s: 0.2      # s
  decimate: 100          # stored samples: every 100th (2 kHz at 200 kHz)
drift:                   # drift against the pattern angle: B0 and the 2 theta, 4 theta harmonics
  enabled: true
  rates_dps: [100.0]     # each at + and -, slow enough to be drift-dominated, fast enough to turn
  turns: 2.0
  decimate: 100
rate_limit:              # largest constant rate the loop holds
  enabled: true
  low_dps: 100.0
  high_dps: 1.0e6
  scan_points: 9          # first round: rates per sign, log-spaced, ends included
  rounds: 5              # the scan included
  probes: 2              # later rounds: rates per sign, log-spaced inside the bracket
  window_s: 0.2          # s
  error_bound_deg: 10.0  # held: run ok and angle_error_max_deg within this
transfer:                # gain and phase of the output angle against the table angle
  enabled: true
  frequencies_hz: [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 180.0, 200.0, 220.0, 250.0, 300.0, 400.0, 500.0]
  angle_amplitude_deg: 30.0
  max_rate_dps: 2000.0   # the rate amplitude is capped here
  cycles: 20.0           # periods in the scored window, at least
  min_window_s: 0.2      # s
  samples_per_period: 40
noise:                   # zero-rate record: Allan deviation, angle random walk, bias instability
  enabled: true
  duration_s: 120.0      # s
  allan_rate_hz: 1000.0  # Hz, block rate of the Allan series
turn_on:                 # from the zero-rate record, from power-on
  enabled: true
  angle_accuracy_deg: 0.5
  average_s: 0.05     # s
  parameter_tolerance: 0.01
  decimate: 100
