"""`lockup ARGS` in the test process: `sim.cli.main` with stdout and stderr captured and
the exit status a subprocess would give. Each command keeps one test through a real
interpreter (`python -m sim.cli`); the others use this, which checks the same statuses
and one-line errors without starting Python and importing the project again (about a
second each on a 2-core machine)."""

from __future__ import annotations

import contextlib
import io
import subprocess

from sim.cli import main


def lockup(*args: str) -> subprocess.CompletedProcess[str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(args))
        except SystemExit as exc:  # argparse's usage errors
            rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    return subprocess.CompletedProcess(["lockup", *args], rc, out.getvalue(), err.getvalue())
