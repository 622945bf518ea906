"""The package's exceptions, one module for all of them.

Each exception carries a message written for the user: it names the file, key,
sample or limit at fault and what was expected. The CLI maps them to exit codes:
``InputError`` -> 2 (malformed input), ``InfeasibleError`` and
``SolverError`` -> 3 (the problem is well formed but cannot be met).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class CapamanError(Exception):
    """Base class of every error the package raises on purpose."""

    exit_code = 1


class InputError(CapamanError, ValueError):
    """Malformed or out-of-range input: a file, a key, a value, a sample.

    The location is data, never parsed back out of the message: ``file``, ``line``
    (1-based), ``table`` (a problem-file table, e.g. "limits" or "quake.fit") and
    ``key``. ``str()`` gives ``file:line: [table] key: message`` with what is known.

    Parameters
    ----------
    message : what is wrong and what was expected, without the location.
    file, line, table, key : where (each optional).
    """

    exit_code = 2

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        table: str | None = None,
        key: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = None if file is None else str(file)
        self.line = line
        self.table = table
        self.key = key

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.file and self.line else (self.file or "")
        name = f"[{self.table}] {self.key}" if self.table and self.key else (f"[{self.table}]" if self.table else "")
        if not name and self.key:
            name = self.key
        parts = [p for p in (where, name) if p]
        return ": ".join([*parts, self.message])

    def located(
        self,
        *,
        file: str | None = None,
        line: int | None = None,
        table: str | None = None,
        key: str | None = None,
    ) -> InputError:
        """A copy with the missing parts of its location filled in (what it knows wins)."""
        return type(self)(
            self.message,
            file=self.file or (None if file is None else str(file)),
            line=self.line or line,
            table=self.table or table,
            key=self.key or key,
        )


class InfeasibleError(CapamanError):
    """A well-formed problem whose limits cannot all be met."""

    exit_code = 3


class SolverError(CapamanError):
    """The optimiser did not converge."""

    exit_code = 3


def suggest(name: str, allowed: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest allowed name, or ``""``."""
    close = difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ""
