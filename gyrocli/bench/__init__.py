"""The virtual test bench (``gyro characterize``): a test plan in the manner of IEEE Std 1431,
run on a scenario's gyroscope through the sweep machinery, and the datasheet it gives.

``plan`` is the plan file, ``series`` turns it into runs and reads the runs back into the
datasheet's quantities, ``rate_limit`` bisects the input-rate limit, ``characterize`` runs
it all, ``datasheet`` assembles, writes and compares datasheets.
"""
