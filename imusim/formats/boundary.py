"""The error boundary of every reader and writer: exceptions of other libraries (and of the
operating system) become one :class:`~imusim.core.errors.UserError` naming the file.

A reader hands its input to numpy, scipy, rosbags (sqlite3, yaml), pyulog, json...; each raises
its own exceptions on damaged input (a truncated ``.db3``, a ``metadata.yaml`` that is not YAML,
a ``.mat`` cell where an array was expected, a timestamp beyond int64). Without a boundary they
reach the command line as "internal error ... this is a bug". With it::

    /data/bag: cannot read the ROS 2 bag (topic /imu, message 12): Invalid or unsupported CDR
    encapsulation (rosbags AnyReaderError)

Which exceptions are the data's, not a bug of ours:

* reading (:func:`reading`, :func:`reads`): ``OSError``, ``EOFError``, ``ValueError`` (with
  ``UnicodeDecodeError``), ``OverflowError``, ``struct.error``, ``zlib.error``, ``sqlite3.Error``
  wherever they are raised, and *any* exception raised inside another library's code (its
  traceback ends outside ``imusim``: a library's own error classes, a ``KeyError`` deep in a
  parser, pathlib's ``RuntimeError`` for a symbolic link loop);
* writing (:func:`writing`, :func:`writes`): ``OSError`` (a full disk, a link loop in the output
  path), ``sqlite3.Error`` (the ROS 2 bag writer's "database or disk is full") and any exception
  raised inside another library's code. A ``ValueError`` of our own is a caller's bug there, not
  the output's problem, and stays one.

An exception raised by ``imusim``'s own code that is none of those (an ``AttributeError``, a
``KeyError`` of our own lookup) stays a bug: the command line reports it as an internal error.
A ``UserError`` passes unchanged. A ``MemoryError`` while reading names the file too: a
damaged size field (an mcap record claiming 2^60 bytes) fails the allocation at once, and a
file too large for memory is worth naming as well; while writing it passes through (the command
line says "out of memory"). The original exception is the new one's ``__cause__``: ``--debug`` shows both.

A reader that knows where it is (a line, a topic and message) says so through the :class:`Where`
the context manager yields, and the error names it.
"""

from __future__ import annotations

import functools
import inspect
import os
import re
import sqlite3
import struct
import zlib
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from imusim.core.errors import UserError

# exceptions that, raised while a reader parses its input, are the input's fault
_DATA_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    OverflowError,
    struct.error,
    zlib.error,
    sqlite3.Error,
    MemoryError,
)
# and while a writer writes its output: the file system's or the storage library's
_OUTPUT_ERRORS = (OSError, sqlite3.Error)
_MESSAGE_CHARS = 200


class Where:
    """Where in its input a reader is, for the error message: ``line`` (1-based file line),
    ``topic`` and ``message`` (0-based index of a message on that topic). Unset: None."""

    __slots__ = ("line", "topic", "message")

    def __init__(self) -> None:
        self.line: int | None = None
        self.topic: str | None = None
        self.message: int | None = None

    def at(self, *, line: int | None = None, topic: str | None = None, message: int | None = None) -> None:
        self.line, self.topic, self.message = line, topic, message

    def describe(self) -> str:
        """' (topic /imu, message 12)', or '' when no topic is known."""
        if self.topic is None:
            return ""
        return (
            f" (topic {self.topic}" + (f", message {self.message}" if self.message is not None else "") + ")"
        )


def _raised_outside_imusim(exc: BaseException) -> bool:
    """True when the innermost frame of ``exc``'s traceback is another package's code."""
    tb = exc.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    module = tb.tb_frame.f_globals.get("__name__", "")
    return not (module == "imusim" or module.startswith("imusim."))


def _origin(exc: BaseException) -> str:
    """'ValueError', 'sqlite3 OperationalError', 'rosbags AnyReaderError': the class, with its
    package unless it is a built-in."""
    cls = type(exc)
    package = cls.__module__.split(".")[0]
    return cls.__name__ if package == "builtins" else f"{package} {cls.__name__}"


def reason(exc: BaseException) -> str:
    """One line saying what went wrong: an OS error's ``strerror``, else the exception's text
    (whitespace collapsed, at most 200 characters) and where it comes from."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    if isinstance(exc, MemoryError):
        return "out of memory (a damaged size field, or more data than fits in memory)"
    text = re.sub(r"\s+", " ", str(exc)).strip()
    if len(text) > _MESSAGE_CHARS:
        text = text[: _MESSAGE_CHARS - 3] + "..."
    return f"{text} ({_origin(exc)})" if text else _origin(exc)


def _within(inner, outer: Path) -> bool:
    try:
        Path(inner).relative_to(outer)
    except (TypeError, ValueError):
        return False
    return True


def _mapped(exc: BaseException, classes: tuple) -> bool:
    if isinstance(exc, UserError) or not isinstance(exc, Exception):
        return False
    if isinstance(exc, MemoryError):
        return MemoryError in classes
    return isinstance(exc, classes) or _raised_outside_imusim(exc)


@contextmanager
def reading(path, what: str):
    """Read ``path`` (a ``what``: "ROS 2 bag", "BROAD trial") inside the boundary; yields a
    :class:`Where` to report the position. An OS error on a file inside ``path`` (a bag's
    storage file) names that file."""
    where = Where()
    try:
        yield where
    except Exception as exc:
        if not _mapped(exc, _DATA_ERRORS):
            raise
        named = path
        filename = getattr(exc, "filename", None)
        if isinstance(exc, OSError) and isinstance(filename, (str, Path)) and _within(filename, Path(path)):
            named = filename
        raise UserError(
            f"cannot read the {what}{where.describe()}: {reason(exc)}", path=named, line=where.line
        ) from exc


@contextmanager
def writing(path, what: str):
    """Write ``path`` (a ``what``: "ROS 2 bag", "EuRoC export") inside the boundary: an OS or
    storage error (a full disk, a symbolic link loop) becomes one line naming ``path``. Removing
    what a failed write left is the writer's job (its temporaries)."""
    where = Where()
    try:
        yield where
    except Exception as exc:
        if not _mapped(exc, _OUTPUT_ERRORS):
            raise
        raise UserError(f"cannot write the {what}{where.describe()}: {reason(exc)}", path=path) from exc


def _path_argument(func: Callable, name: str) -> Callable:
    """A function of (args, kwargs) giving ``func``'s argument ``name``."""
    sig = inspect.signature(func)
    index = list(sig.parameters).index(name)

    def get(args, kwargs):
        return args[index] if index < len(args) else kwargs.get(name, sig.parameters[name].default)

    return get


def _decorator(boundary, what: str, path_arg: str):
    def wrap(func):
        given = _path_argument(func, path_arg)

        def get_path(args, kwargs):
            p = given(args, kwargs)  # a path, or an open file: its name
            return p if isinstance(p, (str, os.PathLike)) else getattr(p, "name", "<stream>")

        if inspect.isgeneratorfunction(func):

            @functools.wraps(func)
            def gen(*args, **kwargs):
                with boundary(get_path(args, kwargs), what):
                    yield from func(*args, **kwargs)

            return gen

        @functools.wraps(func)
        def call(*args, **kwargs):
            with boundary(get_path(args, kwargs), what):
                return func(*args, **kwargs)

        return call

    return wrap


def reads(what: str, path_arg: str = "path"):
    """Decorator: the whole reader inside :func:`reading`, the file being its argument
    ``path_arg`` (generators too: the error comes where the item is drawn)."""
    return _decorator(reading, what, path_arg)


def writes(what: str, path_arg: str = "path"):
    """Decorator: the whole writer inside :func:`writing`, the output being its argument
    ``path_arg``."""
    return _decorator(writing, what, path_arg)


def read_later(path, what: str, read: Callable[[], object]) -> Callable[[], object]:
    """``read`` (a lazy reader's truth, say) to be called later inside :func:`reading` of
    ``path``: the deferred part of a reader keeps the boundary it would have had."""

    def deferred():
        with reading(path, what):
            return read()

    return deferred


__all__ = ["Where", "read_later", "reading", "reads", "reason", "writes", "writing"]
