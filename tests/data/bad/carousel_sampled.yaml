simulation:
  mode: sampled
controller:
  carousel: {rate_dps: 100.0, until_s: 0.2}
