"""Shared CLI plumbing: one-line errors, exit codes."""

from __future__ import annotations

from enum import Enum

import functools
import sys
import warnings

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
    """Turn the library's errors (PointdataError, the ValueErrors of the libraries it calls, OS errors) into
    ``error: <one line>`` and a non-zero exit."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():
                warnings.showwarning = show_warning  # the library's warnings as one "warning: ..." line
                return fn(*args, **kwargs)
        except PointdataError as err:
            fail(str(err), getattr(err, "exit_code", EXIT_ERROR))
        except BrokenPipeError:
            # the reader went away (`pointdata probe x | head -1`): not an error of ours; stop quietly
            import os

            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            sys.exit(0)
        except OSError as err:
            fail(f"{err.filename or ''}: {err.strerror or err}".lstrip(": "))
        except ValueError as err:  # a value the library (numpy, pandas, OpenCV...) refused: still one line
            fail(" ".join(str(err).split()) or type(err).__name__)
        except KeyboardInterrupt:
            typer.echo("interrupted: nothing was written", err=True)
            sys.exit(130)

    return wrapper


def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings from the library as one ``warning: ...`` line (no file:line, no class name)."""
    typer.echo(f"warning: {message}", err=True)


MIN_SIDE_PX, MAX_SIDE_PX = 32, 8192


def parse_size_hw(value: str, option: str = "--size") -> tuple[int, int]:
    """``"288x384"`` -> ``(288, 384)``: HEIGHTxWIDTH, the one order of every --size; sides in [32, 8192] px."""
    try:
        h, w = (int(v) for v in value.lower().replace(" ", "").split("x"))
    except ValueError:
        raise PointdataError(f"expected HEIGHTxWIDTH such as 288x384, got {value!r}", item=option) from None
    if not (MIN_SIDE_PX <= h <= MAX_SIDE_PX and MIN_SIDE_PX <= w <= MAX_SIDE_PX):
        raise PointdataError(f"{h}x{w} (HEIGHTxWIDTH): each side must be {MIN_SIDE_PX} to {MAX_SIDE_PX} px", item=option)
    return h, w


class Side(str, Enum):
    """A split's side (pointdata.splits.SIDES), for ``--side``."""

    train = "train"
    val = "val"
    test = "test"
