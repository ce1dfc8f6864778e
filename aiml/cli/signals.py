"""Signal plumbing shared by the long-running commands (``explore``, ``resume``, ``sweep``)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

from aiml.errors import Terminated


@contextlib.contextmanager
def quiet_swallowed_terminations() -> Iterator[None]:
    """Keep Python from printing a :class:`Terminated` that it swallowed, while the block runs.

    A SIGTERM handler raises ``Terminated`` in whatever code runs when the signal arrives; if that is
    a weakref callback or a ``__del__``, Python ignores the exception and prints "Exception ignored
    in ..." with a traceback. The handlers also set a flag that the loop checks, so the run still
    stops (at the next point) and the command still exits 143; this hook drops the misleading
    message and passes every other unraisable exception on.
    """
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, Terminated):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous
