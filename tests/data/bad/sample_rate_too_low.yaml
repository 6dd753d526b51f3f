simulation:
  sample_rate: 5000.0
