"""The exceptions and the warning category of relvis-warp.

* :class:`RelvisError` is the base of every error the package raises on purpose.
* :class:`InputError` (also a ``ValueError``) is bad user input: a file, a format, a column, a unit, a value.
  Its message is one line and names where the problem is: ``path:line: column 'name': problem (value '...')``.
  The parts are kept as attributes (``path``, ``line``, ``column``, ``value``, ``problem``) for callers such as
  the CLI that want to format them themselves.
* :class:`SourceError` (an :class:`InputError`) is media that cannot be opened or decoded.
* :class:`NotDifferentiableError` (also a ``TypeError``): a torch tensor that requires grad, given to a kernel that
  has no backward pass.
* :class:`RelvisWarning` is a documented repair of the input (rows dropped, rows sorted, frames outside the
  IMU's range, ...), issued through :func:`warn`. ``warnings.simplefilter("error", RelvisWarning)`` makes
  repairs fatal.
"""

from __future__ import annotations

import os
import sys
import warnings

__all__ = ["InputError", "NotDifferentiableError", "RelvisError", "RelvisWarning", "SourceError", "warn"]


class RelvisError(Exception):
    """Base class of the errors relvis-warp raises on purpose (catch it to handle every one of them).

    Args:
        *args: the message (as for ``Exception``).

    Raises:
        Nothing beyond ``Exception``'s constructor.

    Examples:
        >>> from relvis_warp.errors import InputError, RelvisError
        >>> try:
        ...     raise InputError("no such column", path="imu.csv", column="gyro_x")
        ... except RelvisError as e:
        ...     print(e)
        ...
        imu.csv: column 'gyro_x': no such column
    """


class InputError(RelvisError, ValueError):
    """Bad user input (files, formats, columns, units, values), with its location in a one-line message.

    Args:
        problem: what is wrong, e.g. ``"cannot parse as a number"``.
        path: the file (``str`` or ``os.PathLike``), if any.
        line: the 1-based line number in that file, if any.
        column: the column name (or 1-based index), if any.
        value: the offending value, if any; shown with ``repr``.

    Raises:
        TypeError: ``path`` is neither a ``str`` nor ``os.PathLike``.

    Examples:
        >>> from relvis_warp.errors import InputError
        >>> e = InputError("bad unit", path="imu.csv", line=3, value="furlong")
        >>> isinstance(e, ValueError)
        True
        >>> print(e)
        imu.csv:3: bad unit (value 'furlong')
    """

    def __init__(self, problem: str, *, path=None, line: int | None = None, column=None, value=None):
        self.problem = str(problem)
        self.path = os.fspath(path) if path is not None else None
        self.line = line
        self.column = column
        self.value = value
        super().__init__(self._compose())

    def _compose(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path + (f":{self.line}" if self.line is not None else "") + ": "
        elif self.line is not None:
            where = f"line {self.line}: "
        if self.column is not None:
            where += f"column {self.column!r}: "
        msg = where + self.problem
        if self.value is not None:
            msg += f" (value {self.value!r})"
        return " ".join(msg.split("\n"))  # one line, always


class SourceError(InputError):
    """Media (a video, a camera, an image sequence) that cannot be opened or decoded.

    Args:
        problem, path, line, column, value: as for :class:`InputError`.

    Raises:
        TypeError: as :class:`InputError`.

    Examples:
        >>> from relvis_warp.errors import InputError, SourceError
        >>> e = SourceError("cannot decode", path="clip.mp4")
        >>> isinstance(e, InputError)
        True
        >>> print(e)
        clip.mp4: cannot decode
    """


class RelvisWarning(UserWarning):
    """A documented repair of the input, e.g. rows dropped or sorted; see the function that warns.

    Args:
        *args: the message (as for ``UserWarning``).

    Raises:
        Nothing beyond ``UserWarning``'s constructor.

    Examples:
        >>> import warnings
        >>> from relvis_warp.errors import RelvisWarning, warn
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     warn("2 rows dropped")
        ...
        >>> caught[0].category is RelvisWarning, str(caught[0].message)
        (True, '2 rows dropped')
    """


_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def warn(message: str, category: type[Warning] = RelvisWarning) -> None:
    """Issue ``message`` as a :class:`RelvisWarning`, attributed to the first caller outside relvis_warp.

    Readers and alignment functions warn through this so that the warning points at the user's line, however
    deep inside the package the repair happened.

    Args:
        message: the warning, made one line (line breaks become spaces).
        category: the warning class (default :class:`RelvisWarning`).
    Returns:
        None.
    Raises:
        RelvisWarning: (or ``category``) where the warnings filter turns it into an error
            (``warnings.simplefilter("error", RelvisWarning)``).
    """
    level, frame = 2, sys._getframe(1)  # level 1 would be this function
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR + os.sep):
        frame, level = frame.f_back, level + 1
    warnings.warn(" ".join(str(message).split("\n")), category, stacklevel=level)


class NotDifferentiableError(RelvisError, TypeError):
    """A torch tensor that requires grad was passed while autograd records: the kernels have no backward pass,
    so the result would silently leave the graph. Pass ``x.detach()`` (or call under ``torch.no_grad()``).

    Args:
        *args: the message (as for ``TypeError``).

    Raises:
        Nothing beyond ``TypeError``'s constructor.

    Examples:
        >>> from relvis_warp.errors import NotDifferentiableError, RelvisError
        >>> issubclass(NotDifferentiableError, RelvisError)
        True
    """
