plant:
  kxy: 100.0
