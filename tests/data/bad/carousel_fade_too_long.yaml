controller:
  carousel: {rate_dps: 100.0, until_s: 0.01, fade_s: 0.02}
