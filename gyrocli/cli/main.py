"""The ``gyro`` command: the typer app, its command groups (each in its own module) and the
entry point that runs them.

A user's mistake becomes one line on stderr and exit code 2, never a traceback or a box:
the commands' own checks call :func:`.common.fail`, and :func:`main` turns click's usage
errors (a missing argument, an unknown option, ``--seed abc``) into the same one line.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Annotated

import typer
from typer.core import TyperGroup

try:  # typer vendors click from 0.2x on; older releases use click itself
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - depends on the installed typer
    from click import exceptions as click_errors

from .. import __version__
from . import characterize as cli_characterize
from . import init as cli_init
from . import report as cli_report
from . import run as cli_run
from . import sweep as cli_sweep
from .common import CONTEXT_SETTINGS, EXIT_BAD_INPUT, examples_last, one_line


class OneLineErrors(TyperGroup):
    """Usage errors (``--seed abc``, an unknown option) as one line on stderr, exit 2, not a box."""

    def main(self, *args, standalone_mode: bool = True, **kwargs):
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except typer.Abort:
            typer.echo("error: aborted", err=True)
            raise SystemExit(1) from None
        except typer.TyperException as exc:  # click's usage errors, as typer vendors them
            if type(exc).__name__ == "NoArgsIsHelpError" or not hasattr(exc, "format_message"):
                return super().main(*args, standalone_mode=True, **kwargs)  # the help, as usual
            ctx = getattr(exc, "ctx", None)
            hint = f" (see {ctx.command_path} -h)" if ctx is not None else ""
            message = " ".join(exc.format_message().replace("Value error, ", "").split())
            typer.echo(f"error: {message}{hint}", err=True)
            raise SystemExit(getattr(exc, "exit_code", 2)) from None
        raise SystemExit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings=CONTEXT_SETTINGS,
    help="Simulate direct-angle MEMS vibratory gyroscopes (Chi & Chen 2011).",
    epilog="""\b
Examples:
  gyro run configs/paper.yaml              the paper's case
  gyro run configs/paper.yaml --json       its metrics as JSON
  gyro sweep configs/sweep_paper_mc.yaml   20 seeds
  gyro compare tests/baselines/paper.json runs/paper.h5
  gyro report runs/paper.h5                its figures, one HTML page""",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gyrocli {__version__}")
        raise typer.Exit()


@app.callback()
def gyro(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """gyrocli: run, sweep, report and compare gyroscope scenarios."""


cli_init.register(app)
cli_run.register(app)
cli_sweep.register(app)
cli_report.register(app)
cli_characterize.register(app)
examples_last(app)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``gyro`` (the console script and ``python -m gyrocli``) and return its exit code.

    Click's usage errors are printed as one line, ``error: ...`` with the command to ask
    for help, and exit 2; everything else keeps the commands' own exit codes.
    """
    command = typer.main.get_command(app)
    try:
        code = command.main(args=argv, prog_name="gyro", standalone_mode=False)
    except click_errors.NoArgsIsHelpError as exc:
        typer.echo(exc.ctx.get_help())
        return EXIT_BAD_INPUT
    except click_errors.UsageError as exc:
        where = exc.ctx.command_path if exc.ctx is not None else "gyro"
        typer.echo(f"error: {one_line(exc.format_message())} (see '{where} -h')", err=True)
        return EXIT_BAD_INPUT
    except click_errors.ClickException as exc:
        typer.echo(f"error: {one_line(exc.format_message())}", err=True)
        return exc.exit_code
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        return 1
    return code if isinstance(code, int) else 0


def run_main() -> None:  # pragma: no cover - the console script's entry point
    """Exit with :func:`main`'s code."""
    sys.exit(main())
