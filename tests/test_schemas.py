"""Every JSON output is strict RFC 8259 JSON and valid against the schema the package ships."""

from __future__ import annotations

import json

import pytest

from edubal_drake.jsonout import SCHEMAS, schema

from .conftest import run_cli


def strict_load(text: str):
    """json.loads that refuses NaN and Infinity (Python's json accepts them by default)."""
    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def validate(data, name: str) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema(name))
    errors = sorted(validator.iter_errors(data), key=lambda e: list(e.path))
    assert not errors, [f"{list(e.path)}: {e.message}" for e in errors[:5]]


@pytest.mark.parametrize("name", SCHEMAS)
def test_the_shipped_schemas_are_valid_schemas(name):
    import jsonschema

    jsonschema.Draft202012Validator.check_schema(schema(name))


def test_paper_and_linearize_json(tmp_path):
    result = run_cli("paper", "--json", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    validate(strict_load(result.stdout), "paper")
    validate(strict_load((tmp_path / "paper.json").read_text()), "paper")
    result = run_cli("linearize", "--json")
    assert result.returncode == 0, result.stderr
    validate(strict_load(result.stdout), "linearize")


def test_verify_json_with_unbounded_margins_is_strict(tmp_path):
    """A spec whose margins include unbounded ones (null in JSON, never Infinity)."""
    spec = tmp_path / "s.yaml"
    spec.write_text("name: schema-check\ncontroller: {type: lqr4, rate_hz: 200, delay_samples: 1,"
                    " design: dlqr}\nrequirements: {phase_margin_deg: 10, gain_margin_upper_db: 1}"
                    "\n")
    result = run_cli("verify", str(spec), "--out", str(tmp_path / "out"))
    assert result.returncode in (0, 1), result.stderr
    text = (tmp_path / "out" / "schema-check.json").read_text()
    data = strict_load(text)
    validate(data, "verify")
    assert "null" in text  # the unbounded margins
    # the HTML report stands alone: its figures are inside it; each figure also as SVG
    page = (tmp_path / "out" / "schema-check.html").read_text()
    assert page.count("data:image/png;base64,") >= 2
    for png in (tmp_path / "out").glob("schema-check_*.png"):
        assert png.with_suffix(".svg").read_text().lstrip().startswith(("<?xml", "<svg"))


def test_montecarlo_json(tmp_path):
    out = tmp_path / "mc.json"
    result = run_cli("montecarlo", "--scenario", "siso-step", "--samples", "2", "--duration", "1",
                     "--workers", "1", "--json", str(out))
    assert result.returncode == 0, result.stderr
    data = strict_load(out.read_text())
    validate(data, "montecarlo")
    assert data["samples"] == 2 and len(data["passed"]) == 2
