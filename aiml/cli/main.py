"""The ``aiml`` command line (Typer) and its error funnel.

Every command imports its heavy machinery (torch, scipy, plugins) lazily, so ``aiml
--help`` and ``aiml plugins list`` stay fast. The commands live in one module per group
(:mod:`aiml.cli.run_commands`, :mod:`~aiml.cli.analysis`, :mod:`~aiml.cli.inspect_commands`,
:mod:`~aiml.cli.plugin_commands`); this module registers them and runs the app behind
:func:`run`, which turns every failure into one line and an exit code:

======  ==============================================================================
exit    meaning
======  ==============================================================================
0       done
1       a failure of the environment (disk full, file system read-only) or an internal
        error ("internal error, please report it"; ``--debug`` shows the traceback)
2       bad input: a config value, an option, a file; nothing was written
3       the plant failed while running (the run is marked interrupted; resume it)
130     interrupted by Ctrl-C (a second one aborts the point in flight)
143     terminated by SIGTERM (the run is marked interrupted; resume it)
======  ==============================================================================
"""

from __future__ import annotations

import errno
import sys
from typing import Any

from aiml.cli import analysis, inspect_commands, run_commands, sweep_commands  # noqa: F401  (register the commands)
from aiml.cli.app import STATE, app, stderr_console
from aiml.cli.plugin_commands import add_plugin_commands
from aiml.errors import AimlError, Terminated

INTERNAL_ERROR = 1
USAGE_ERROR = 2

#: errno values that describe the user's environment, not a bug (one line, exit 1).
ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EIO}
#: errno values that describe a path the user gave (one line, exit 2).
PATH_ERRNOS = {errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG}


def _click_exit_code(exc: BaseException) -> int | None:
    """The exit code of a click/Typer control-flow exception, shown as click would; ``None`` for others.

    Matched by class name and attributes, not by module: Typer 0.2x vendors click as ``typer._click``
    (with ``Abort`` and ``Exit`` in ``typer.exceptions``), older releases use the ``click`` package.
    """
    names = {cls.__name__ for cls in type(exc).__mro__}
    if "Abort" in names:  # click's form of KeyboardInterrupt inside a command
        stderr_console().print("[red]aborted[/]")
        return 130
    if "Exit" in names and hasattr(exc, "exit_code"):
        return int(exc.exit_code)
    if "ClickException" in names and hasattr(exc, "show"):
        exc.show()
        return int(getattr(exc, "exit_code", USAGE_ERROR))
    return None


def _os_error_line(exc: OSError) -> tuple[str, int] | None:
    """One line and an exit code for an operating-system error the user can act on, else ``None``."""
    where = f": {exc.filename!r}" if exc.filename else ""
    if exc.errno in PATH_ERRNOS:
        return f"{exc.strerror or exc}{where}", USAGE_ERROR
    if exc.errno in ENVIRONMENT_ERRNOS:
        return f"{exc.strerror or exc}{where}", INTERNAL_ERROR
    return None


def invoke(args: list[str] | None = None, application: Any = None) -> int:
    """Run ``application`` (default: the aiml app) on ``args`` (default: ``sys.argv[1:]``); the exit code."""
    console = stderr_console()
    try:
        result: Any = (application or app)(args=args, standalone_mode=False)
    except AimlError as exc:
        if STATE["debug"]:
            raise
        console.print(f"[red]error:[/] {exc}", highlight=False, soft_wrap=True)
        return exc.exit_code
    except Terminated:
        console.print("[red]terminated[/] (SIGTERM): the run is marked interrupted; `aiml resume` continues it")
        return 143
    except KeyboardInterrupt:
        console.print("[red]aborted[/]")
        return 130
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except Exception as exc:
        code = _click_exit_code(exc)
        if code is not None:
            return code
        if STATE["debug"]:
            raise
        line = _os_error_line(exc) if isinstance(exc, OSError) else None
        if line is not None:
            console.print(f"[red]error:[/] {line[0]}", highlight=False, soft_wrap=True)
            return line[1]
        console.print(
            f"[red]internal error, please report it[/] (rerun with --debug for the traceback): "
            f"{type(exc).__name__}: {exc}",
            highlight=False,
            soft_wrap=True,
        )
        return INTERNAL_ERROR
    code = result if isinstance(result, int) else 0
    if code == 130:  # Typer 0.2x turns a KeyboardInterrupt inside a command into a returned 130
        console.print("[red]aborted[/]")
    return code


def run() -> None:
    """Console-script entry point."""
    add_plugin_commands()
    sys.exit(invoke())


if __name__ == "__main__":
    run()
