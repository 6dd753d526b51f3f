"""``gyro report`` (placeholder until implemented)."""


def register(app) -> None:
    """Add the report command to the typer app."""
