"""``gyro sweep`` and ``gyro compare`` (placeholder until implemented)."""


def register(app) -> None:
    """Add the sweep and compare commands to the typer app."""
