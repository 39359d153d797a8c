"""Command-line interface: ``edubal COMMAND ...``.

Exit codes: 0 success, 1 a check failed (a reproduction row is a MISMATCH),
2 bad input (the message names the field and the fix; no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class InputError(Exception):
    """Bad user input: reported as one line, exit code 2."""


def _load_params(path: str | None):
    from .params import ParamsError, load_params

    try:
        return load_params(path)
    except ParamsError as err:
        raise InputError(str(err)) from None


def _write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as err:
        raise InputError(f"{path}: cannot write ({err.strerror}); choose a writable --out") from None


def _cmd_paper(args: argparse.Namespace) -> int:
    from .analysis.reproduce import reproduce

    params = _load_params(args.params)
    result = reproduce(params)
    data = result.to_json()
    if args.out:
        out = Path(args.out)
        _write(out / "paper.json", json.dumps(data, indent=2) + "\n")
        _write(out / "paper.md", _paper_markdown(result, args.params))
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(result.to_text())
        print()
        print("all rows agree with the paper" if result.ok
              else "some rows do not agree with the paper (MISMATCH/FAILS)")
    return EXIT_OK if result.ok else EXIT_FAILED


def _paper_markdown(result, params_path: str | None) -> str:
    src = params_path or "the paper's parameters (defaults)"
    return (
        "# EduBal: the paper reproduced by Drake\n\n"
        f"Parameters: {src}. Every computed value comes from the Drake model built from "
        "`urdf/edubal.urdf`; verdicts are explained in `docs/modeling.md`.\n\n"
        + result.to_markdown() + "\n"
    )


def _cmd_linearize(args: argparse.Namespace) -> int:
    import numpy as np

    from .analysis.linearize import linearize_servo_plant

    model = linearize_servo_plant(_load_params(args.params))
    data = {"state": list(model.state), "outputs": list(model.outputs),
            "inputs": list(model.inputs), "A": model.A.tolist(), "B": model.B.tolist(),
            "C": model.C.tolist(), "D": model.D.tolist(),
            "theta_eq_deg": float(np.degrees(model.info["theta_eq"]))}
    if args.json:
        print(json.dumps(data, indent=2))
        return EXIT_OK
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        print(f"state x = ({', '.join(model.state)}), input u = {model.inputs[0]}, "
              f"output y = ({', '.join(model.outputs)})")
        print(f"linearized at the upright equilibrium, body tilt {data['theta_eq_deg']:.4f} deg")
        for name in "ABCD":
            print(f"{name} =\n{getattr(model, name)}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``edubal``."""
    parser = argparse.ArgumentParser(
        prog="edubal", description="Model, analyse and verify the EduBal balancing robot in Drake.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("paper", help="reproduce the paper's Sections 2-3 and compare with it")
    p.add_argument("--params", metavar="FILE", help="parameter YAML (default: the paper's values)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--out", metavar="DIR", help="also write DIR/paper.md and DIR/paper.json")
    p.set_defaults(func=_cmd_paper)

    p = sub.add_parser("linearize", help="linearize the Drake diagram (servo + plant) at upright")
    p.add_argument("--params", metavar="FILE", help="parameter YAML (default: the paper's values)")
    p.add_argument("--json", action="store_true", help="print JSON (keys A, B, C, D, state)")
    p.set_defaults(func=_cmd_linearize)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``edubal`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"edubal: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("edubal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
