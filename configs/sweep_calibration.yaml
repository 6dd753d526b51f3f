# The start-up calibration of configs/paper_calibrated.yaml, taken apart: the start-up fit
# alone, with the virtual carousel, with the park, with both. 20 seeds each.
#   gyro sweep configs/sweep_calibration.yaml -o runs/calibration
name: calibration
description: Start-up fit, with and without the virtual carousel and the park.
base: paper_calibrated.yaml
set:
  output.traces: false
grid:
  controller.carousel.rate_dps: [0.0, 3000.0]
  controller.park.enabled: [false, true]
seeds: 20
seed: 2011
