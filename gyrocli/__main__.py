"""``python -m gyrocli`` is the ``gyro`` command."""

from .cli import app

app(prog_name="gyro")
