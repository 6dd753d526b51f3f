observer:
  startup_fit_s: 0.45
controller:
  carousel: {rate_dps: 100.0, until_s: 0.6, fade_s: 0.02}
  park: {enabled: true}
