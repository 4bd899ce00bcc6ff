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


def friendly(fn):
    """Turn the library's errors (PointdataError, the ValueErrors of the libraries it calls, OS errors) into
    ``error: <one line>`` and a non-zero exit."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except PointdataError as err:
            fail(str(err))
        except OSError as err:
            fail(f"{err.filename or ''}: {err.strerror or err}".lstrip(": "))
        except ValueError as err:  # a value the library (numpy, pandas, OpenCV...) refused: still one line
            fail(" ".join(str(err).split()) or type(err).__name__)
        except KeyboardInterrupt:
            typer.echo("interrupted: nothing was written", err=True)
            sys.exit(130)

    return wrapper
