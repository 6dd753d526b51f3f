rate:
  kind: wobble
