plant:
  m: 0
