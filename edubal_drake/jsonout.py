"""Strict JSON (RFC 8259) from analysis results: no NaN, no Infinity, plain Python numbers."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["strict_json", "schema", "SCHEMAS"]

#: The JSON Schemas shipped with the package (draft 2020-12), by output name.
SCHEMAS = ("paper", "linearize", "verify", "verify_summary", "montecarlo")


def strict_json(obj):
    """``obj`` with numpy values as Python numbers and every NaN or infinity as None.

    An unbounded margin (inf) therefore appears as ``null``; dump the result
    with ``json.dumps(..., allow_nan=False)`` to be sure nothing else slips through.
    """
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def schema(name: str) -> dict:
    """The JSON Schema of an output (:data:`SCHEMAS`), as shipped in ``edubal_drake/schemas``."""
    import json
    from importlib.resources import files

    if name not in SCHEMAS:
        raise KeyError(f"no schema {name!r}; one of {', '.join(SCHEMAS)}")
    return json.loads(files("edubal_drake").joinpath("schemas", f"{name}.schema.json").read_text())
