"""Shared CLI plumbing: one-line errors, exit codes."""

from __future__ import annotations

import functools
import sys

import typer

from ..errors import PointdataError

EXIT_ERROR = 1
EXIT_PROBLEMS = 3  # validate / check found problems


def fail(message: str, code: int = EXIT_ERROR) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def items_not_imported(count: int, what: str, report: str | None = None) -> None:
    """The one rule of the import commands (docs/exit-codes.md): items that were not imported are
    listed (and saved in the report); the command still exits 0, with this warning on stderr."""
    if count:
        where = f" (listed above and in {report})" if report else " (listed above)"
        typer.echo(f"warning: {count} {what} not imported{where}; the rest was. --strict: write nothing "
                   f"and exit {EXIT_PROBLEMS} instead", err=True)


def friendly(fn):
    """Turn the library's errors (and OS errors) into ``error: <one line>`` and a non-zero exit."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except PointdataError as err:
            fail(str(err), getattr(err, "exit_code", EXIT_ERROR))
        except OSError as err:
            fail(f"{err.filename or ''}: {err.strerror or err}".lstrip(": "))
        except KeyboardInterrupt:
            typer.echo("interrupted: nothing was written", err=True)
            sys.exit(130)

    return wrapper
