"""The project's error family. The CLI turns each into a one-line message and an exit status.

- ``SpecError``: a YAML spec is malformed or invalid (file, line, field path).
- ``DataError``: a log, trace, gain file or packet is malformed (file, field or line).
- ``SolverError``: a numerical solver failed or returned an unusable status (exit 1).
- ``InfeasibleError``: the design problem has no certified solution (exit 1).
- ``DependencyError``: an optional dependency is missing (exit 2), with how to install it.
"""

from __future__ import annotations


class WncsError(Exception):
    """Base of every error the CLI reports cleanly: one line, and ``exit_code`` as the status.

    Parameters
    ----------
    message : str
        The one-line message (what was wrong, what was expected).
    """

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class InputError(WncsError):
    """Bad input: exit status 2."""

    exit_code = 2


class LocatedError(InputError):
    """Bad input at a known place: the message starts ``FILE:LINE: FIELD: ``."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.file, self.line, self.field = file, line, field
        where = ""
        if file:
            where = f"{file}:{line}: " if line else f"{file}: "
        if field:
            where += f"{field}: "
        super().__init__(where + message)


class SpecError(LocatedError):
    """A spec file is invalid. Message form: ``FILE:LINE: FIELD.PATH: what was expected``.

    Parameters
    ----------
    message : str
        What was expected, and the allowed values.
    file : str, optional
        The file (message prefix ``FILE:`` or ``FILE:LINE:``).
    line : int, optional
        The line in the file, 1-based.
    field : str, optional
        The field path, e.g. ``design.lqr.Q``.
    """


class DataError(LocatedError):
    """A data file (log, trace, gain file, predictor, packet) is invalid (exit status 2).

    Parameters
    ----------
    message : str
        What was expected, and the allowed values.
    file : str, optional
        The file (message prefix ``FILE:`` or ``FILE:LINE:``).
    line : int, optional
        The line in the file, 1-based.
    field : str, optional
        The field path, e.g. ``design.lqr.Q``.
    """


class DependencyError(InputError):
    """An optional dependency is missing (exit status 2).

    Parameters
    ----------
    message : str
        Which dependency, and how to install it.
    """


class SolverError(WncsError):
    """A solver failed or returned an unusable status (exit status 1).

    Parameters
    ----------
    message : str
        Which solver and status, and what to try.
    """

    exit_code = 1


class InfeasibleError(SolverError):
    """No certified solution exists for the posed problem: a result, not a crash (exit 1).

    Parameters
    ----------
    message : str
        What was not certified, and what to relax.
    """

    exit_code = 1
