observer:
  startup_fit_s: 0.48
controller:
  park: {enabled: true}
