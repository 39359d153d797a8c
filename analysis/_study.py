"""Shared command line of the studies in analysis/: --params FILE and --out DIR."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edubal_drake.params import Params, ParamsError, load_params


class StudyInputError(SystemExit):
    """Bad input: the message has been printed as one line; exit code 2."""


def study_setup(name: str, doc: str, argv=None, add_arguments=None, out_subdir: str = ""):
    """Parse the common arguments (plus ``add_arguments(parser)``), load the parameters and
    create the output folder. Returns (args, params, out folder); on bad input prints one
    line naming the problem and raises :class:`StudyInputError` (exit code 2)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--params", metavar="FILE", help="parameter YAML (default: the paper's)")
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    from edubal_drake import progress

    progress.enable()  # bars on a terminal's stderr only
    try:
        params: Params = load_params(args.params)
    except ParamsError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        raise StudyInputError(2) from None
    out = Path(args.out) / out_subdir
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        print(f"{name}: error: cannot create {out} ({err.strerror}); choose a writable --out",
              file=sys.stderr)
        raise StudyInputError(2) from None
    return args, params, out
