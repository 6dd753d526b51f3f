rate:
  kind: table
  file: no_such_table.csv
