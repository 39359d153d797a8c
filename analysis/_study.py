"""What the runnable studies of this folder share: the example controllers' folder and writing
a study's Markdown and JSON (``OUT/STEM.md``, ``OUT/STEM.json``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def example_controllers() -> Path:
    """The example controllers as installed, or this checkout's."""
    from edubal_drake.shipped import examples_path

    examples = examples_path() / "controllers"
    return examples if examples.exists() else Path(__file__).resolve().parents[1] / "examples" / \
        "controllers"


def run(doc: str, stem: str, compute, markdown, argv=None) -> dict:
    """Parse ``--out``, compute the study on the example controllers, write and print it."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--out", default="out", help="output folder (default out)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = compute(example_controllers())
    (out / f"{stem}.md").write_text(markdown(data))
    (out / f"{stem}.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    print(markdown(data))
    print(f"wrote {out / (stem + '.md')} and .json")
    return data
