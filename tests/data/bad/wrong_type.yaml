plant:
  m: heavy
