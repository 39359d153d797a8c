"""Shared command line of the studies in analysis/: --params FILE and --out DIR."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edubal_drake.params import Params, ParamsError, load_params


class StudyInputError(SystemExit):
    """Bad input: the message has been printed as one line; exit code 2."""


def study_setup(name: str, doc: str, argv=None, add_arguments=None, out_subdir: str = "",
                with_params: bool = True):
    """Parse the common arguments (plus ``add_arguments(parser)``), load the parameters and
    create the output folder. Returns (args, params, out folder); on bad input prints one
    line naming the problem and raises :class:`StudyInputError` (exit code 2).
    ``with_params`` False: a study of the paper's robot only (no ``--params``)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    if with_params:
        parser.add_argument("--params", metavar="FILE",
                            help="parameter YAML (default: the paper's)")
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    from edubal_drake import progress

    progress.enable()  # bars on a terminal's stderr only
    try:
        params: Params = load_params(getattr(args, "params", None))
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


def example_controllers() -> Path:
    """The example controllers as installed, or this checkout's."""
    from edubal_drake.shipped import examples_path

    examples = examples_path() / "controllers"
    if examples.exists():
        return examples
    return Path(__file__).resolve().parents[1] / "examples" / "controllers"


def write_study(out: Path, stem: str, data: dict, markdown: str) -> None:
    """``OUT/STEM.md`` and strict ``OUT/STEM.json``, the Markdown printed."""
    import json

    (out / f"{stem}.md").write_text(markdown)
    (out / f"{stem}.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    print(markdown)
    print(f"wrote {out / (stem + '.md')} and .json")


def study_spec(name: str, path: str | None, seconds: float):
    """(spec path, spec, params, designed controller, uncertainty box) of a robustness study:
    ``path`` or the shipped paper spec; ``seconds`` (its effort) checked too. Bad input: one
    line, :class:`StudyInputError`."""
    from edubal_drake.controllers import design_controller
    from edubal_drake.shipped import examples_path
    from edubal_drake.verify.spec import load_spec, spec_params, spec_uncertainty

    if not 0.1 <= seconds <= 3600:
        print(f"{name}: error: --seconds: got {seconds}; use 0.1 .. 3600", file=sys.stderr)
        raise StudyInputError(2)
    path = path or str(examples_path() / "specs" / "paper_lqr4.yaml")
    try:
        spec = load_spec(path)
        params = spec_params(spec)
        return path, spec, params, design_controller(spec.controller, params), spec_uncertainty(spec)
    except (ParamsError, OSError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        raise StudyInputError(2) from None
