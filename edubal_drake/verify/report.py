"""The outcome of ``edubal verify`` and its reports: the checked requirements as Markdown, HTML
(figures embedded), strict JSON and JUnit XML, and the figures (PNG and SVG).
"""

from __future__ import annotations

import dataclasses as dc
import html
import json
import math
import typing
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..jsonout import strict_json
from .spec import MODELS, Spec

__all__ = ["Requirement", "VerificationResult"]


#: The report's sections, in its order; every requirement belongs to one.
SECTIONS = ("stability", "margins", "robustness", "region of attraction", "scenarios")


@dc.dataclass
class Requirement:
    """One checked requirement.

    ``section`` is one of :data:`SECTIONS`; ``model`` (``as_run``, ``ideal`` or empty) and
    ``point`` (a loop-breaking point or empty) say where it was checked; ``sentence`` says
    in words why a failed requirement fails (see :meth:`why`).
    """

    name: str
    value: str
    limit: str
    passed: bool
    detail: str = ""
    seconds: float = 0.0
    section: str = "margins"
    model: str = ""
    point: str = ""
    sentence: str = ""
    #: The spec's requirement key it checks (``gain_margin_upper_db``, ``stable``, ...).
    key: str = ""

    def why(self) -> str:
        """One sentence: why this requirement fails (naming its model and loop point)."""
        return self.sentence or f"{self.name} is {self.value}, required {self.limit}."


@dc.dataclass
class VerificationResult:
    """All checks of one spec, and the data behind them."""

    spec: Spec
    requirements: list
    data: dict
    figures: dict = dc.field(default_factory=dict)
    #: Folder of the figure files (the HTML report embeds them from there).
    figure_dir: typing.Optional[Path] = None

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements)

    # ---------------------------------------------------------------- reports
    def to_json(self) -> dict:
        """The result as strict JSON data (RFC 8259: no NaN or Infinity; unbounded -> null)."""
        return strict_json({"name": self.spec.name, "passed": self.passed,
                            "requirements": [dc.asdict(r) for r in self.requirements],
                            "data": self.data})

    def failures(self) -> list:
        """The failed requirements, in the report's order of sections."""
        return sorted((r for r in self.requirements if not r.passed),
                      key=lambda r: SECTIONS.index(r.section) if r.section in SECTIONS else 99)

    def failure_sentences(self) -> list:
        """Why the spec fails: one sentence per failed requirement of the spec, naming the
        model and the loop points (a margin requirement failing at several points of one
        model is one sentence; a model whose nominal loop is unstable is one sentence for all
        its margins)."""
        failures = self.failures()
        unstable = {r.model for r in failures if r.key == "stable"}
        groups: dict = {}
        for r in failures:
            if r.section == "margins" and r.model in unstable:
                continue  # said by its model's nominal-stability sentence
            group = (r.key, r.model) if r.section == "margins" and r.key else (id(r),)
            groups.setdefault(group, []).append(r)
        out = []
        for rows in groups.values():
            first = rows[0]
            if first.key == "stable":
                count = sum(1 for r in self.requirements
                            if r.section == "margins" and r.model == first.model)
                out.append(f"{MODEL_PHRASE[first.model]}, the nominal closed loop is unstable"
                           + (f": none of its {count} margin checks can hold." if count else "."))
            elif len(rows) == 1:
                out.append(first.why())
            else:
                label = first.name.split(" [")[0].split(" (")[0]
                limit = first.limit.removeprefix(">= ")
                where = "; ".join(f"{point_phrase(r.model, r.point)} {_three_digits(r.value)}"
                                  for r in rows)
                out.append(f"{MODEL_PHRASE.get(first.model, first.model)}, the {label} is below "
                           f"the required {limit} at {len(rows)} points: {where}.")
        return out

    def failing_brief(self) -> list:
        """The failed requirements in a few words each, as a class summary lists them
        (``upper gain margin, as_run: plant input, sensor theta``: the points as a spec's
        ``at:`` names them)."""
        out: dict = {}
        unstable = {r.model for r in self.requirements if r.key == "stable" and not r.passed}
        for r in self.failures():
            if r.section == "margins" and r.model in unstable:
                continue
            if r.key == "stable":
                out[("stable", r.model)] = [f"unstable nominal loop, {r.model}"]
                continue
            label = r.name.split(" [")[0].split(" (")[0] if r.section == "margins" else r.name
            words = out.setdefault((label, r.model), [label + (f", {r.model}" if r.model and
                                                               r.section == "margins" else "")])
            if r.point and r.point != "sensors":
                words.append(r.point)
        return [w[0] + (": " + ", ".join(w[1:]) if len(w) > 1 else "") for w in out.values()]

    def margin_matrix(self, model: str) -> list:
        """The margins matrix of ``model`` (``as_run`` or ``ideal``): rows ``(point, cells)``
        over the loop-breaking points, a cell ``(text, state)`` per column of
        :data:`MATRIX_COLUMNS` (lower and upper gain margin, phase, delay, disk), ``state``
        ``"ok"`` or ``"bad"`` against the spec's limit there, ``"free"`` where the spec sets
        none; the cells of an unstable broken loop read ``unstable``, their state ``"bad"``
        where the spec sets a limit, else ``"unstable"``. The lower gain margin is the gain
        reduction tolerated, a positive number of dB as the spec's limit reads."""
        from .spec import margin_requirements

        loops = self.data.get("margins", {}).get(model, {}).get("loops", [])
        period = float(self.data.get("controller", {}).get("period") or 1.0)
        limits: dict = {}
        for mr in margin_requirements(self.spec):
            if model in mr.models:
                for point in mr.points or [lp["loop"] for lp in loops]:
                    key = (mr.key, point)
                    limits[key] = max(limits.get(key, -math.inf), mr.minimum)
        rows = []
        for lp in loops:
            cells = []
            for key, _title in MATRIX_COLUMNS:
                limit = limits.get((key, lp["loop"]))
                if not lp["stable"]:
                    cells.append(("unstable", "unstable" if limit is None else "bad"))
                    continue
                measure, text = _matrix_value(lp, key, period)
                state = "free" if limit is None else ("ok" if measure >= limit else "bad")
                cells.append((text, state))
            rows.append((lp["loop"], cells))
        return rows

    def _limit_text(self, model: str) -> list:
        """Per column of the matrix, the spec's limits on ``model`` in words."""
        from .spec import margin_requirements

        period = float(self.data.get("controller", {}).get("period") or 1.0)
        out = []
        for key, _title in MATRIX_COLUMNS:
            found = [mr for mr in margin_requirements(self.spec)
                     if mr.key == key and model in mr.models]
            words = []
            for mr in found:
                value = (samples_text(mr.minimum, period) if key == "delay_margin_samples"
                         else f"{mr.minimum:g}{_UNITS[key]}")
                where = "every point" if mr.points is None else ", ".join(mr.points)
                words.append(f">= {value} at {where}")
            out.append("; ".join(words) or "no limit")
        return out

    def _sections(self) -> list:
        """(section, its requirements) for the sections after the margins, in order."""
        return [(name, [r for r in self.requirements if r.section == name])
                for name in SECTIONS[2:]]

    def _controller_text(self) -> str:
        c = self.data.get("controller") or {}
        if not c:
            return ""
        delay = c.get("delay_samples", 0)
        text = (f"{c.get('type', '?')} at {1 / c['period']:.4g} Hz, compute delay {delay} "
                f"controller sample{'' if delay == 1 else 's'}, {c.get('states', 0)} "
                f"state{'' if c.get('states', 0) == 1 else 's'} of its own")
        gamma = (c.get("info") or {}).get("gamma")
        if isinstance(gamma, float):
            text += (f"; H-infinity gamma {gamma:.4g} (the weights are "
                     f"{'met' if gamma <= 1 else 'not met'} on the synthesis model)")
        return text

    def to_markdown(self) -> str:
        """The report as Markdown: verdict, why it fails, margins matrices, robustness, region
        of attraction, scenarios, figures."""
        held = sum(r.passed for r in self.requirements)
        lines = [f"# Verification: {self.spec.name}: {'PASS' if self.passed else 'FAIL'}", "",
                 f"**{'PASS' if self.passed else 'FAIL'}**: {held} of {len(self.requirements)} "
                 "checks hold (a requirement is checked at each of its points and models).", ""]
        failures = self.failures()
        if failures:
            lines += ["## Why it fails", ""] + [f"- {t}" for t in self.failure_sentences()] + [""]
        lines += [f"Controller: {self._controller_text()} "
                  f"(`{json.dumps(strict_json(dc.asdict(self.spec.controller)))}`).", "",
                  f"Firmware judged: {self._firmware_text()}.", ""]
        if self.data.get("margins"):
            lines += ["## Margins at every loop-breaking point", "",
                      "Cells: the margin; ok / **FAIL** against the spec's limit there (none: no "
                      "limit set). Unbounded margins say so.", ""]
            for model in MODELS:
                lines += [f"### {_MODEL_TITLE[model]}", "", _MODEL_TEXT[model] + ".", "",
                          "| point | " + " | ".join(t for _, t in MATRIX_COLUMNS) + " |",
                          "|---" * (1 + len(MATRIX_COLUMNS)) + "|"]
                for point, cells in self.margin_matrix(model):
                    lines.append(f"| {point} | " + " | ".join(
                        _md_cell(text, state) for text, state in cells) + " |")
                lines += ["| *limit* | " + " | ".join(self._limit_text(model)) + " |"]
                dm = self.data["margins"].get(model, {}).get("multiloop_disk_margin")
                if dm is not None:
                    lines += ["", f"Multi-loop disk margin (D-scaled bound, all four sensors at "
                                  f"once): {dm:.3g}."]
                lines.append("")
            lines += _md_table([r for r in self.requirements
                                if r.section in ("stability", "margins")], "All margin checks")
        for name, rows in self._sections():
            if rows:
                lines += [f"## {name[0].upper()}{name[1:]}", ""] + _md_table(rows)
        for title, name in self.figures.items():
            lines += ["", f"![{title}]({name})"]
        return "\n".join(lines) + "\n"

    def _firmware_text(self) -> str:
        fw = self.data.get("firmware") or {}
        return f"{fw.get('code', 'python')}: {fw.get('judged', '')}".rstrip(": ")

    def to_html(self) -> str:
        """The report as one standalone HTML page (figures inside), in the Markdown's order."""
        esc = html.escape
        verdict = "PASS" if self.passed else "FAIL"
        held = sum(r.passed for r in self.requirements)
        failures = self.failures()
        parts = [f"<header><h1>EduBal verification: {esc(self.spec.name)} "
                 f"<span class='verdict {verdict.lower()}'>{verdict}</span></h1>"
                 f"<p class='lead'>{held} of {len(self.requirements)} checks hold (a "
                 "requirement is checked at each of its points and models).</p>"
                 "</header>"]
        if failures:
            parts.append("<section id='why'><h2>Why it fails</h2><ul class='why'>"
                         + "".join(f"<li>{esc(t)}</li>" for t in self.failure_sentences())
                         + "</ul></section>")
        parts.append(f"<p>Controller: {esc(self._controller_text())}. Firmware judged: "
                     f"{esc(self._firmware_text())}.</p>")
        if self.data.get("margins"):
            blocks = []
            for model in MODELS:
                head = "".join(f"<th>{esc(t)}</th>" for _, t in MATRIX_COLUMNS)
                body = "".join(
                    f"<tr><th scope='row'>{esc(point)}</th>"
                    + "".join(f"<td class='{state}'>{esc(text)}{_MARK.get(state, '')}</td>"
                              for text, state in cells) + "</tr>"
                    for point, cells in self.margin_matrix(model))
                limits = "".join(f"<td class='limit'>{esc(t)}</td>"
                                 for t in self._limit_text(model))
                dm = self.data["margins"].get(model, {}).get("multiloop_disk_margin")
                multi = ("" if dm is None else f"<p>Multi-loop disk margin (D-scaled bound, all "
                         f"four sensors at once): {dm:.3g}.</p>")
                blocks.append(f"<h3>{esc(_MODEL_TITLE[model])}</h3><p class='model'>"
                              f"{esc(_MODEL_TEXT[model])}.</p><table class='matrix' "
                              f"id='matrix-{model}'><tr><th>point</th>{head}</tr>{body}"
                              f"<tr><th scope='row'>limit</th>{limits}</tr></table>{multi}")
            checks = [r for r in self.requirements if r.section in ("stability", "margins")]
            parts.append("<section id='margins'><h2>Margins at every loop-breaking point</h2>"
                         "<p class='legend'><span class='ok'>meets its limit</span> "
                         "<span class='bad'>below its limit</span> <span class='free'>no "
                         "limit set</span>; unbounded margins say so.</p>" + "".join(blocks)
                         + f"<details><summary>All {len(checks)} margin checks</summary>"
                         + _html_table(checks) + "</details></section>")
        for name, rows in self._sections():
            if rows:
                parts.append(f"<section id='{name.replace(' ', '-')}'><h2>{esc(name[0].upper())}"
                             f"{esc(name[1:])}</h2>{_html_table(rows)}</section>")
        if self.figures:
            parts.append("<section id='figures'><h2>Figures</h2>" + "".join(
                f"<figure><img src='{self._image_source(n)}' alt='{esc(t)}'>"
                f"<figcaption>{esc(t)} (also <a href='{esc(n)}'>PNG</a>, "
                f"<a href='{esc(_svg_name(n))}'>SVG</a>)</figcaption></figure>"
                for t, n in self.figures.items()) + "</section>")
        return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>EduBal verification: {esc(self.spec.name)}: {verdict}</title>
<style>{REPORT_CSS}</style></head>
<body>{"".join(parts)}</body></html>
"""

    def _image_source(self, name: str) -> str:
        """The figure as a data URI, so the HTML report stands alone (moved or attached as one
        file); its file name when the file is not there."""
        import base64

        path = self.figure_dir / name if self.figure_dir is not None else None
        if path is None or not path.is_file():
            return html.escape(name)
        return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode()

    def to_junit(self) -> str:
        suite = ET.Element("testsuite", name=f"edubal-verify.{self.spec.name}",
                           tests=str(len(self.requirements)),
                           failures=str(sum(not r.passed for r in self.requirements)),
                           time=f"{sum(r.seconds for r in self.requirements):.3f}")
        for r in self.requirements:
            case = ET.SubElement(suite, "testcase", classname=f"edubal.verify.{self.spec.name}",
                                 name=r.name, time=f"{r.seconds:.3f}")
            if not r.passed:
                failure = ET.SubElement(case, "failure", message=f"{r.value} (limit {r.limit})")
                failure.text = r.detail
        suites = ET.Element("testsuites")
        suites.append(suite)
        return ET.tostring(suites, encoding="unicode", xml_declaration=True)


#: The columns of a margins matrix: (requirement key, title).
MATRIX_COLUMNS = (("gain_margin_lower_db", "lower gain margin (reduction)"),
                  ("gain_margin_upper_db", "upper gain margin"),
                  ("phase_margin_deg", "phase margin"),
                  ("delay_margin_samples", "delay margin"),
                  ("disk_margin", "disk margin"))
_UNITS = {"gain_margin_lower_db": " dB", "gain_margin_upper_db": " dB",
          "phase_margin_deg": " deg", "delay_margin_samples": "", "disk_margin": ""}
_MODEL_TITLE = {"as_run": "As run (the firmware on the station)",
                "ideal": "Ideal (the paper's model)"}
_MARK = {"ok": " \u2713", "bad": " \u2717"}

#: The report's style: one column that reflows from phones to wide screens.
REPORT_CSS = (
    "body{font-family:system-ui,sans-serif;margin:0 auto;padding:1em;max-width:1100px;"
    "line-height:1.4;color:#1f2328} h1{font-size:1.5em} h2{margin-top:1.6em;"
    "border-bottom:1px solid #d0d7de} .verdict{padding:0 .4em;border-radius:4px;color:#fff}"
    ".verdict.pass{background:#1a7f37} .verdict.fail{background:#cf222e}"
    "ul.why li{margin:.3em 0} table{border-collapse:collapse;width:100%;margin:.5em 0}"
    "td,th{border:1px solid #d0d7de;padding:4px 6px;text-align:left;vertical-align:top;"
    "overflow-wrap:break-word} th{background:#f6f8fa} td.verdict{white-space:nowrap}"
    "td.ok{background:#dafbe1}"
    "td.bad,td.unstable{background:#ffebe9;font-weight:bold;color:#a40e26}"
    "td.free{color:#57606a} td.limit{font-size:.85em;color:#57606a}"
    "tr.bad td.verdict{color:#cf222e;font-weight:bold} tr.ok td.verdict{color:#1a7f37}"
    "td.detail{font-size:.85em;color:#57606a} .legend span{padding:0 .4em;border-radius:3px}"
    ".legend .ok{background:#dafbe1} .legend .bad{background:#ffebe9} .legend .free{"
    "color:#57606a} img{max-width:100%;height:auto} figure{margin:1em 0}"
    "p.model{font-size:.9em;color:#57606a}")


def _matrix_value(loop: dict, key: str, period: float) -> tuple:
    """A matrix cell's measure (compared with the spec's limit as the requirement is) and text."""
    if key == "delay_margin_samples":
        seconds = loop.get("delay_margin_s")
        return (math.inf if seconds is None else seconds / period), delay_text(seconds, period)
    raw = loop.get(key)
    if key == "gain_margin_lower_db":  # the gain reduction tolerated, as the limit reads
        if raw is None:
            return math.inf, "unbounded (down to 0)"
        return -raw, f"{-raw + 0.0:.3g} dB"
    if raw is None:
        return math.inf, "unbounded"
    return raw, f"{raw + 0.0:.3g}{_UNITS[key]}"


def _three_digits(text: str) -> str:
    """The decimal numbers of a value's text to three significant digits (15.02 deg ->
    15 deg)."""
    import re

    return re.sub(r"-?\d+\.\d+", lambda m: f"{float(m.group()) + 0.0:.3g}", text)


def _md_cell(text: str, state: str) -> str:
    return {"ok": f"{text} ok", "bad": f"**{text} FAIL**", "unstable": "unstable"}.get(state, text)


def _md_table(rows: list, title: str = "") -> list:
    out = ([f"### {title}", ""] if title else []) + [
        "| requirement | value | limit | verdict | detail |", "|---|---|---|---|---|"]
    out += [f"| {r.name} | {r.value} | {r.limit} | {'pass' if r.passed else '**FAIL**'} | "
            f"{r.detail} |" for r in rows]
    return out + [""]


def _html_table(rows: list) -> str:
    esc = html.escape
    return ("<table><tr><th>requirement</th><th>value</th><th>limit</th><th>verdict</th>"
            "<th>detail</th></tr>" + "".join(
                f"<tr class='{'ok' if r.passed else 'bad'}'><td>{esc(r.name)}</td>"
                f"<td>{esc(r.value)}</td><td>{esc(r.limit)}</td><td class='verdict'>"
                f"{'pass' if r.passed else 'FAIL'}</td><td class='detail'>{esc(r.detail)}</td>"
                "</tr>" for r in rows) + "</table>")

#: How a sentence of the report names a model.
MODEL_PHRASE = {"as_run": "As run", "ideal": "On the ideal model"}

#: How a sentence of the report names a loop-breaking point, by model.
_POINT_PHRASE = {
    "controller output": "the controller output (the wheel-speed reference)",
    "sensor phi": "the wheel-angle sensor (phi)",
    "sensor phi_dot": "the wheel-speed sensor (phi_dot)",
    "sensor theta": "the tilt sensor (theta)",
    "sensor theta_dot": "the tilt-rate sensor (theta_dot)",
}


def point_phrase(model: str, point: str) -> str:
    """A loop-breaking point in words: ``plant input`` is the motor voltage as run, the
    wheel-speed reference after the compute delay on the ideal model."""
    if point == "plant input":
        return ("the motor voltage" if model == "as_run" else
                "the plant input (the wheel-speed reference after the compute delay)")
    if point == "controller output" and model == "ideal":
        return "the controller output (the wheel-speed reference before the compute delay)"
    return _POINT_PHRASE.get(point, f"the {point}")


def seconds_text(seconds: float) -> str:
    """A duration to three significant digits in ms below a second, else in s."""
    if seconds is None or not math.isfinite(seconds):
        return "unbounded"
    if abs(seconds) < 1.0:
        return f"{seconds * 1e3 + 0.0:.3g} ms"
    return f"{seconds + 0.0:.3g} s"


def delay_text(seconds: float, period: float) -> str:
    """A delay margin as it reads: ``5 ms (1 controller sample)``; ``unbounded``."""
    if seconds is None or not math.isfinite(seconds):
        return "unbounded"
    samples = f"{seconds / period + 0.0:.3g}"
    return f"{seconds_text(seconds)} ({samples} controller sample{'' if samples == '1' else 's'})"


def samples_text(samples: float, period: float) -> str:
    """A delay given in controller samples, with its duration: ``1 controller sample (5 ms)``."""
    n = f"{samples:g}"
    return f"{n} controller sample{'' if n == '1' else 's'} ({seconds_text(samples * period)})"



def _fmt(x: float, unit: str = "", digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x + 0.0:.{digits}g}{unit}"  # + 0.0 turns -0 into 0


_MODEL_TEXT = {
    "ideal": "ideal model (the paper's first-order servo and exact states, sampled at the controller "
             "rate with its compute delay)",
    "as_run": "as-run model (station motors and sensors, estimators, 1 kHz PI loops, controller and "
              "delay, lifted; not in it: saturation, backlash, quantization, noise, supervisor)",
}



def _svg_name(png: str) -> str:
    return png[:-4] + ".svg" if png.endswith(".png") else png


def _save(fig, out: Path, png: str) -> None:
    """A figure as PNG (for the report) and SVG (vector, for a thesis), each whole or not at
    all."""
    from ..files import atomic_output

    for name, fmt in ((png, "png"), (_svg_name(png), "svg")):
        with atomic_output(out / name, None) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)


def _figures(name: str, nyquist: dict, law, designed, mc, params, out: Path) -> dict:
    """Nyquist, Monte Carlo margin histograms, stability map (the spec ``name``'s files)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.margins import frequency_grid, loop_response
    from ..analysis.robust.sampled import Uncertain, stability_map

    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    fig, ax = plt.subplots(figsize=(6, 4.5))
    near = [np.array([-1.0 + 0j])]
    for (label, loop), color in zip(nyquist.items(), ("C0", "C1")):
        omega = frequency_grid(loop.A, loop.dt)
        L = loop_response(loop, omega)[:, 0, 0]
        ax.plot(L.real, L.imag, color=color, label=f"{label} (omega > 0)")
        ax.plot(L.real, -L.imag, "--", color=color, alpha=0.5)
        # the direction of increasing frequency: arrows along the curve where it is in view
        shown = np.nonzero(np.abs(L + 1) < 4)[0]
        for k in shown[np.linspace(0, len(shown) - 1, 6).astype(int)[1:-1]] if shown.size > 6 else []:
            ax.annotate("", xy=(L[k + 1].real, L[k + 1].imag), xytext=(L[k].real, L[k].imag),
                        arrowprops=dict(arrowstyle="-|>", color=color, lw=1.2))
        near.append(L[np.abs(L + 1) < 4])
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    phi = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(phi), np.sin(phi), color="0.6", lw=0.8, ls=":", label="unit circle")
    # limits: the whole curve within |L + 1| < 4 (where the margins are read), -1 included
    pts = np.concatenate(near)
    pts = np.concatenate([pts, pts.conj()])
    pad = 0.15 * max(np.ptp(pts.real), np.ptp(pts.imag), 1.0)
    ax.set_xlim(pts.real.min() - pad, pts.real.max() + pad)
    ax.set_ylim(pts.imag.min() - pad, pts.imag.max() + pad)
    ax.set_aspect("equal", adjustable="box")  # the unit circle round
    ax.set_xlabel("Re L [-]")
    ax.set_ylabel("Im L [-]")
    ax.set_title(f"{name}: Nyquist of the loop broken at the wheel-speed reference u\n"
                 f"({designed.kind}, {1 / designed.period:g} Hz, delay {designed.delay_samples} "
                 "samples)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, out, f"{name}_nyquist.png")
    plt.close(fig)
    figures["Nyquist diagram at the wheel-speed reference, ideal and as-run"] = f"{name}_nyquist.png"

    if mc is not None and mc.margins:
        fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
        for ax, (key, label) in zip(axes, (("gain_margin_lower_db", "lower GM [dB]"),
                                           ("phase_margin_deg", "phase margin [deg]"),
                                           ("disk_margin", "disk margin [-]"))):
            values = mc.margins[key]
            values = values[np.isfinite(values)]
            # Samples that barely differ (a narrow box) get one bar around their value.
            spread = np.ptp(values) if values.size else 0.0
            if values.size and spread <= 1e-9 * max(1.0, float(np.max(np.abs(values)))):
                ax.hist(values, bins=1, range=(values[0] - 0.5, values[0] + 0.5))
            else:
                ax.hist(values, bins=30)
            ax.set_xlabel(label)
        axes[0].set_ylabel("samples")
        fig.suptitle(f"{name}: margins over {len(mc.margins['disk_margin'])} Monte Carlo samples",
                     fontsize=9)
        fig.tight_layout()
        _save(fig, out, f"{name}_margin_histograms.png")
        plt.close(fig)
        figures["Margin distributions (Monte Carlo)"] = f"{name}_margin_histograms.png"

    xs, ys, m = stability_map(params, Uncertain("robot.l", 0.02, 0.3),
                              Uncertain("servo.t_em", 0.02, 0.5), law, 1 / designed.period,
                              designed.delay_samples, points=90)
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(6, 4.5))
    span = float(np.max(np.abs(m))) + 1.0
    stable_colour, unstable_colour = "#9ecae1", "#fc9272"
    ax.contourf(xs, ys, m, levels=[-span, 0.0, span], colors=[stable_colour, unstable_colour])
    ax.contourf(xs, ys, m, levels=[0.0, span], colors="none", hatches=["//"])
    ax.contour(xs, ys, m, levels=[0.0], colors="k", linewidths=2)
    nominal, = ax.plot(params.robot.l, params.servo.t_em, "w*", ms=12, mec="k", label="nominal")
    ax.legend(handles=[Patch(facecolor=stable_colour, label="stable (spectral radius < 1)"),
                       Patch(facecolor=unstable_colour, hatch="//", label="unstable"),
                       nominal], fontsize=8, loc="upper right")
    ax.set_xlabel("l [m]")
    ax.set_ylabel("t_EM [s]")
    ax.set_title(f"{name}: stability map of the sampled loop (black: boundary)", fontsize=9)
    fig.tight_layout()
    _save(fig, out, f"{name}_stability_map.png")
    plt.close(fig)
    figures["Stability over l and t_EM"] = f"{name}_stability_map.png"
    return figures


def _roa_figure(name: str, out: Path, roa_check) -> dict:
    """The region-of-attraction slice (the spec ``name``'s file)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.roa.continuous import plot_roa_slice

    fig, ax = plt.subplots(figsize=(6, 4.5))
    plot_roa_slice(roa_check, ax)
    ax.set_title(f"{name}: region of attraction, slice phi = phi_d = 0", fontsize=9)
    fig.tight_layout()
    _save(fig, out, f"{name}_roa_slice.png")
    plt.close(fig)
    return {"Region of attraction: certified set, simulated boundary, samples":
            f"{name}_roa_slice.png"}

