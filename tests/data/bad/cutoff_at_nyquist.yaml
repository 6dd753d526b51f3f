angle:
  cutoff_hz: 100000.0
