"""Command-line plumbing shared by the ``senseexpo-*`` CLIs: one-line errors with exit status 2, writable-output checks.

Every CLI reports bad input -- an unknown flag or a bad value, a missing or foreign file, an
empty map list, an output folder it cannot write, a full disk -- as ONE line on stderr,
``<prog>: error: <what is wrong, naming the file, flag or value>``, and exits with status 2;
never with a traceback. A CLI builds its parser with :class:`OneLineArgumentParser`, checks
its output folders with :func:`require_writable_folder` before any work, and runs its body
through :func:`run_main`, which turns the library's errors and OS errors into that line.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from senseexpo_gym.errors import ConfigError, SenseExpoError

#: Exit status of a run refused for bad input (argparse's own status for a bad command line).
BAD_INPUT_STATUS = 2


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines included) collapsed to one space, so an error stays one line."""
    return " ".join(str(text).split())


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``<prog>: error: <message> (see <prog> --help)``, and exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print the one-line error to stderr and exit with status 2 (argparse's own prints the usage block too)."""
        self.exit(BAD_INPUT_STATUS, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def fail(prog: str, message: str) -> int:
    """Print ``<prog>: error: <message>`` as one line to stderr; returns the exit status 2."""
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr)
    return BAD_INPUT_STATUS


def require_writable_folder(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Create ``path`` (with its parents) and check a file can be made in it; returns it, else a :class:`ConfigError` naming it.

    Called before any work, so a read-only, foreign or mistyped output folder is refused at once
    rather than after the run, and nothing is half-written. The probe file leaves no trace.
    """
    folder = Path(path).expanduser()
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{what} {folder} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ConfigError(f"{what} {folder} is not writable ({exc.strerror or exc})") from exc
    return folder


def check_predictor_specs(specs: Sequence[str]) -> None:
    """Build each predictor spec once, so an unknown name or a missing, foreign or corrupt checkpoint is refused before any work."""
    from senseexpo_gym.predictors.registry import make_predictor

    for spec in specs:
        make_predictor(spec)


def os_error_message(exc: OSError, output: str | os.PathLike | None = None) -> str:
    """``<file>: <OS reason>`` for an OS error; one that names no file (a write on a full disk) names ``output`` instead."""
    reason = exc.strerror or (os.strerror(exc.errno) if exc.errno else str(exc)) or type(exc).__name__
    if exc.filename is not None:
        names = f"{exc.filename} -> {exc.filename2}" if exc.filename2 is not None else str(exc.filename)
        return f"{names}: {reason}"
    return f"{reason} (writing {output})" if output is not None else reason


def run_main(prog: str, body: Callable[[], int], output: str | os.PathLike | None = None) -> int:
    """``body()``'s exit status; a library error, ``ValueError`` or ``OSError`` raised anywhere in it gives one line and status 2.

    ``output`` (the file or folder the command writes) is named for an OS error that names no
    file of its own, such as "No space left on device" while writing.
    """
    try:
        return body()
    except SenseExpoError as exc:  # before OSError: MapNotFoundError is a FileNotFoundError with its own message
        return fail(prog, str(exc) or type(exc).__name__)
    except OSError as exc:
        return fail(prog, os_error_message(exc, output))
    except ValueError as exc:
        return fail(prog, str(exc) or type(exc).__name__)
