# The paper's case run for 100 s (20 M steps) with decimated traces: the memory check, and a
# long record for Allan deviation. The rate keeps its 10 Hz sine after 0.5 s.
name: long
seed: 1
rate: {kind: paper, start_s: 0.5, amplitude_dps: 200.0, frequency_hz: 10.0}
simulation:
  duration: 100.0
  sample_rate: 200000.0
  chunk_steps: 200000
metrics:
  angle_window: [0.5, 100.0]
  param_window: [10.0, 100.0]
  state_window: [0.005, 0.01]
output:
  decimate: 200        # 1 kHz traces: 100 k rows per signal
  compression: gzip
