# The paper's hardware question (section 6: 200 kHz, a 10-bit DAC): what sample rate and DAC
# resolution does the method need once the control is held by a DAC between samples?
# Sample rate 50 kHz - 1 MHz x DAC 8 - 16 bits (range +-50 uN, about 3x the largest
# control), for each compensation: none, half-sample prediction, sinc gain, both.
#   gyro sweep configs/sweep_sampled.yaml -o runs/sampled
name: sampled
description: Sampled (DAC zero-order hold) mode, sample rate x DAC bits x compensation.
base: paper.yaml
set:
  simulation.mode: sampled
  noise.reference_rate_hz: 200000.0   # the sensor's noise density is fixed, not its per-sample sigma
  simulation.dac_full_scale_n: 5.0e-5
grid:
  simulation.sample_rate: [50000.0, 100000.0, 200000.0, 500000.0, 1000000.0]
  simulation.dac_bits: [8, 10, 12, 14, 16]
  simulation.predict: [false, true]
  simulation.sinc_correction: [false, true]
seeds: 3
seed: 2011
