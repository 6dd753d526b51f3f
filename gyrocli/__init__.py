"""gyrocli: simulate direct-angle MEMS vibratory gyroscopes (Chi & Chen 2011) and beyond."""

__version__ = "0.1.0"
