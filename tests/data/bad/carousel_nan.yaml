controller:
  carousel: {rate_dps: .nan, until_s: 0.2}
