"""Analysis of a run's stream: the angle readout (``angle``), window statistics and the
metric names (``metrics``), the exact error attribution (``attribution``), the Allan
series (``allan``), and the test bench's estimators on finished records (``bench``: scale
factor, drift harmonics, transfer function, noise terms, settling). Pure numpy/scipy; every
piece but ``bench`` streams, chunk by chunk.
"""
