# A quick test plan: every series of the full plan (configs/plan_ieee1431.yaml), at fewer
# rates and frequencies and with a shorter zero-rate record; about a minute on two cores for
# the paper's case. The Allan deviation of an 8 s record reaches tau ~ 1 s only: its bias
# instability is an upper bound, not the floor.
name: quick
settle_s: 0.3           # s after the plan's rate begins, before a window opens (the full plan waits 1 s)
scale_factor:
  rates_dps: [100.0, 300.0, 1000.0]   # each at + and -, at least one full turn
  turns: 1.0
  min_window_s: 0.2
  decimate: 100
drift:
  rates_dps: [200.0]    # + and -: the pattern visits every angle
  turns: 1.0
  decimate: 100
rate_limit:
  low_dps: 100.0
  high_dps: 1.0e6
  scan_points: 5         # first round: rates per sign, log-spaced, ends included
  rounds: 3
  probes: 1             # per sign and round
  window_s: 0.1
  error_bound_deg: 10.0  # held: ok, and the angle error's largest excursion within this
transfer:
  frequencies_hz: [5.0, 20.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 500.0]
  angle_amplitude_deg: 30.0
  max_rate_dps: 2000.0
  cycles: 10.0
  min_window_s: 0.2
  samples_per_period: 40
noise:
  duration_s: 8.0
  allan_rate_hz: 1000.0
turn_on:
  angle_accuracy_deg: 0.5
  average_s: 0.05
  parameter_tolerance: 0.01
  decimate: 20
