"""What every command shares: the consoles, exit codes and the one-line failure."""

from __future__ import annotations

import inspect
import signal
import sys
from contextlib import contextmanager
from typing import Annotated

import typer
from rich.console import Console

err_console = Console(stderr=True)
EXIT_BAD_INPUT, EXIT_DIVERGED = 2, 3
# Stopped by Ctrl-C (SIGINT) or SIGTERM: the shell's 128 + signal number.
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
# Every command takes -h as well as --help.
CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"]}
# Wide enough that no table of gyrocli's is ever wrapped or cut when piped into a file or a CI log.
PIPED_WIDTH = 10_000


def stdout_console() -> Console:
    """The console for tables on stdout.

    In a terminal, rich fits tables to the window. Piped (a CI log, a file, ``| grep``), a
    table is printed at its full width: no cell is wrapped onto a second line or cut with an
    ellipsis, so scripts can read every value.
    """
    if sys.stdout.isatty():
        return Console()
    return Console(width=PIPED_WIDTH, soft_wrap=False, no_color=True, highlight=False)


def one_line(message: str) -> str:
    """A message with its line breaks and runs of spaces folded into single spaces."""
    return " ".join(str(message).split())


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    """One line on stderr, then exit."""
    typer.echo(f"error: {one_line(message)}", err=True)
    raise typer.Exit(code)


EXAMPLES = "\b\nExamples:"


def examples_last(app: typer.Typer) -> None:
    """Move the "Examples:" paragraph of each command's docstring to the end of its --help.

    Typer prints a docstring above the tables of arguments and options, and the epilog below
    them; each command keeps its examples in its docstring (a paragraph opened by click's
    ``\\b``, so the lines are kept as written), and this makes them its epilog.
    """
    for info in app.registered_commands:
        doc = inspect.getdoc(info.callback) or ""
        text, found, examples = doc.partition(EXAMPLES)
        if found and info.epilog is None:
            info.help = info.help or text.rstrip()
            info.epilog = (EXAMPLES + examples).rstrip()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so a command stops as it does on Ctrl-C."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated


@contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM stops the command like Ctrl-C: temp files removed, what is finished kept."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread (an embedding application): leave its handler
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# Options of the commands that run many runs (gyro sweep, gyro characterize): one definition.
WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        "-j",
        min=1,
        help="Worker processes (default: one per core). With --scheduler local: the LocalCluster's workers.",
    ),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Dask: 'local' starts a LocalCluster; an address (tcp://host:8786) uses a running scheduler.",
    ),
]
ResumeOption = Annotated[
    bool,
    typer.Option("--resume", help="Skip runs whose complete, checksum-verified file is in the folder."),
]
AllowDivergedOption = Annotated[
    bool, typer.Option("--allow-diverged", help="Exit 0 even when runs diverged (they stay recorded).")
]
AllowLargeOption = Annotated[
    bool,
    typer.Option(
        "--allow-large",
        help="Run even if the estimate (runs x each run's time; workers x a run's memory) "
        "is beyond 1 h or 4 GB.",
    ),
]

# A scenario key overridden for one command (gyro run, validate, characterize).
ScenarioSetOption = Annotated[
    list[str],
    typer.Option(
        "--set",
        "-s",
        metavar="KEY=VALUE",
        help="Override a key: dotted.key=value (YAML); repeatable. A mapping merges into the block: "
        "plant.orbit={semi_major: 2e-6} keeps the orbit's other keys.",
    ),
]
