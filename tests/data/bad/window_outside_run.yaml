metrics:
  angle_window: [0.5, 2.0]
