"""Build the API reference (HTML) from the package's numpydoc docstrings with pdoc.

    python tools/api_docs.py [--out DIR]      # make docs: out/api/index.html

Every public module of ``edubal_drake`` gets a page; the data-only packages (docs, examples,
urdf, data), the studies (scripts), private modules and ``__main__`` (which would run the CLI)
are left out.
"""

from __future__ import annotations

import argparse
import os
import pkgutil
import sys
from pathlib import Path

#: Not API: data-only packages, and the studies (scripts, run with python -m).
NOT_API = ("edubal_drake.docs", "edubal_drake.examples", "edubal_drake.urdf",
           "edubal_drake.data", "edubal_drake.studies")


def public_modules() -> list[str]:
    """The modules to document, in import order."""
    import edubal_drake

    names = ["edubal_drake"]
    for info in pkgutil.walk_packages(edubal_drake.__path__, "edubal_drake."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts) or info.name.startswith(NOT_API):
            continue
        names.append(info.name)
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/api", help="output folder (default out/api)")
    args = parser.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import importlib

    import pdoc
    import pdoc.render

    modules = public_modules()
    # Packages whose names load lazily (a module __getattr__): pdoc reads the namespace, so
    # resolve every name of their __all__ first.
    for name in modules:
        module = importlib.import_module(name)
        if hasattr(module, "__getattr__"):
            for attr in getattr(module, "__all__", ()):
                setattr(module, attr, getattr(module, attr))
    pdoc.render.configure(docformat="numpy", footer_text="edubal-drake API reference",
                          show_source=True, search=True)
    out = Path(args.out)
    import warnings

    # pdoc walks a package's submodules itself as well; the repeats are harmless
    warnings.filterwarnings("ignore", message="The module specification")
    pdoc.pdoc(*modules, output_directory=out)
    print(f"wrote {out / 'index.html'} ({len(list(out.rglob('*.html')))} pages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
