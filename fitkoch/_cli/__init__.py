"""The `fitkoch` command line: a thin argparse layer over the library.

Each subcommand is one small function; `main(argv=None)` returns the exit status, so it can be
tested directly. Bad option values and unreadable inputs end in one line on stderr naming the
problem, and exit status 2. The modules: `parser` (the arguments), `common`, `setup` (JAX and
its cache), `generate` (curve, curtain, skirt, demo), `fitcmd` (`fitkoch fit`), `workers`
(the rows, side by side), `targets` (one target's row), `outputs` (progress, summary).
"""

from __future__ import annotations

import sys

from .common import _UsageError
from .fitcmd import _cmd_fit
from .parser import _parser
from .setup import _setup_jax

__all__ = ["main"]


def main(argv=None) -> int:
    """Run the command line with `argv` (default `sys.argv[1:]`); returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except _UsageError as err:
        print(err, file=sys.stderr)
        return 2
    except SystemExit as exit_:  # --help, --version
        return int(exit_.code or 0)
    try:
        if args.func is not _cmd_fit:  # `fit` sets JAX up where it fits: here or in workers
            _setup_jax()
        return args.func(args)
    except KeyboardInterrupt as err:  # Ctrl-C: one line, status 130 (128 + SIGINT)
        print(f"fitkoch: {str(err) or 'interrupted'}", file=sys.stderr)
        return 130
    except Exception as err:
        if not isinstance(err, _user_errors()):
            raise
        print(f"fitkoch: error: {err}", file=sys.stderr)
        return 2


def _user_errors() -> tuple:
    """The errors that are the user's input (one line, status 2), not fitkoch's bugs: value
    and file errors, and fitkoch's own of the modules loaded (one not loaded raised none)."""
    errors = [ValueError, OSError]
    for module, name in (("fitkoch._koch", "InterferenceError"),
                         ("fitkoch._render", "RenderError")):
        if module in sys.modules:
            errors.append(getattr(sys.modules[module], name))
    return tuple(errors)
