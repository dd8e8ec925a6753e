"""hecal's command line (typer): ``hecal solve``, ``analyze``, ``simulate``, ``version``.

Each command is a thin wrapper over a plain function in its own module, which tests and Python
users call directly: :func:`hecal.cli.solve.run_solve`, :func:`hecal.cli.analyze.run_analyze`.
Every :class:`~hecal.errors.HecalError` becomes one red line ``error: <message>`` on stderr and
the error's exit code (2 bad input, 3 degenerate motions); never a traceback.
"""

import sys

from hecal.cli import analyze as _analyze  # noqa: F401  (registers the command)
from hecal.cli import check as _check  # noqa: F401
from hecal.cli import devices as _devices  # noqa: F401
from hecal.cli import handeye as _handeye  # noqa: F401
from hecal.cli import plan as _plan  # noqa: F401
from hecal.cli import report as _report  # noqa: F401
from hecal.cli import simulate as _simulate  # noqa: F401
from hecal.cli import solve as _solve  # noqa: F401
from hecal.cli import target as _target  # noqa: F401
from hecal.cli import verify as _verify  # noqa: F401
from hecal.cli import version as _version  # noqa: F401
from hecal.cli import view as _view  # noqa: F401
from hecal.cli._app import app
from hecal.cli._output import print_error
from hecal.cli.analyze import run_analyze
from hecal.cli.simulate import run_simulate
from hecal.cli.solve import run_solve
from hecal.errors import HecalError

__all__ = ["app", "main", "run_analyze", "run_simulate", "run_solve"]


def main(argv=None) -> None:
    """Console-script entry point: run the app; a HecalError is one line and its exit code."""
    try:
        app(args=argv, prog_name="hecal")
    except HecalError as error:  # commands handle their own; this catches anything outside them
        print_error(error)
        sys.exit(error.exit_code)
