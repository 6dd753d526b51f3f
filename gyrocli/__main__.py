"""``python -m gyrocli`` and the ``gyro`` console script.

A sweep (``gyro sweep``, ``gyro characterize``) on local processes starts its worker server
before anything else: the server's imports (about 0.6 s) then run on another core while
this process imports the command line (about 1 s), instead of after it.
"""

import sys


def main() -> None:
    """Run the ``gyro`` command line and exit with its code."""
    local = not any(arg.startswith("--scheduler") for arg in sys.argv)
    if sys.argv[1:2] in (["sweep"], ["characterize"]) and local:
        from .batch.server import start

        start()
    from .cli.main import run_main

    run_main()


if __name__ == "__main__":
    main()
