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


@dc.dataclass
class Requirement:
    """One checked requirement."""

    name: str
    value: str
    limit: str
    passed: bool
    detail: str = ""
    seconds: float = 0.0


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

    def margin_table(self) -> list[list[str]]:
        """Rows (point, then GM lower/upper [dB], PM [deg], delay [s], disk for ideal and as-run)."""
        margins = self.data.get("margins", {})
        by_model = {m: {lp["loop"]: lp for lp in margins.get(m, {}).get("loops", [])} for m in MODELS}
        points = list(dict.fromkeys([*by_model["as_run"], *by_model["ideal"]]))

        def cells(loop):
            if loop is None:
                return ["-"] * 5
            if not loop["stable"]:
                return ["unstable"] + [""] * 4
            return [_num(loop["gain_margin_lower_db"], "{:.2f}", "-inf"),
                    _num(loop["gain_margin_upper_db"], "{:.2f}"),
                    _num(loop["phase_margin_deg"], "{:.1f}"), _num(loop["delay_margin_s"], "{:.4f}"),
                    _num(loop["disk_margin"], "{:.3f}")]

        return [[p, *cells(by_model["ideal"].get(p)), *cells(by_model["as_run"].get(p))]
                for p in points]

    def to_markdown(self) -> str:
        lines = [f"# Verification: {self.spec.name}", "",
                 f"**{'PASS' if self.passed else 'FAIL'}**: "
                 f"{sum(r.passed for r in self.requirements)} of {len(self.requirements)} "
                 "requirements hold.", "",
                 f"Controller: `{json.dumps(strict_json(dc.asdict(self.spec.controller)))}`", "",
                 f"Firmware judged: {self._firmware_text()}", "",
                 "| requirement | value | limit | verdict | detail |", "|---|---|---|---|---|"]
        for r in self.requirements:
            lines.append(f"| {r.name} | {r.value} | {r.limit} | {'pass' if r.passed else '**FAIL**'} "
                         f"| {r.detail} |")
        margins = self.data.get("margins", {})
        if margins:
            lines += ["", "## Margins at every loop-breaking point, ideal and as-run", "",
                      f"Ideal: {_MODEL_TEXT['ideal']}. As-run: {_MODEL_TEXT['as_run']}. "
                      "Unbounded margins: inf; `-` not a point of that model.", "",
                      "| point | " + " | ".join(f"{m}: {c}" for m in ("ideal", "as-run") for c in
                                                _MARGIN_COLUMNS) + " |",
                      "|---" * (1 + 2 * len(_MARGIN_COLUMNS)) + "|"]
            lines += ["| " + " | ".join(row) + " |" for row in self.margin_table()]
            for m in MODELS:
                dm = margins.get(m, {}).get("multiloop_disk_margin")
                if dm is not None:
                    lines.append(f"\nMulti-loop disk margin, {m} model (D-scaled bound, all four "
                                 f"controller inputs at once): {dm:.3f}")
        for title, name in self.figures.items():
            lines += ["", f"![{title}]({name})"]
        return "\n".join(lines) + "\n"

    def _firmware_text(self) -> str:
        fw = self.data.get("firmware") or {}
        return f"{fw.get('code', 'python')}: {fw.get('judged', '')}".rstrip(": ")

    def to_html(self) -> str:
        rows = "".join(
            f"<tr class='{'ok' if r.passed else 'bad'}'><td>{html.escape(r.name)}</td>"
            f"<td>{html.escape(r.value)}</td><td>{html.escape(r.limit)}</td>"
            f"<td>{'pass' if r.passed else 'FAIL'}</td><td>{html.escape(r.detail)}</td></tr>"
            for r in self.requirements)
        figures = "".join(f"<figure><img src='{self._image_source(n)}' alt='{html.escape(t)}'>"
                          f"<figcaption>{html.escape(t)} (also <a href='{html.escape(n)}'>PNG"
                          f"</a>, <a href='{html.escape(_svg_name(n))}'>SVG</a>)</figcaption>"
                          f"</figure>" for t, n in self.figures.items())
        verdict = "PASS" if self.passed else "FAIL"
        header = "".join(f"<th>{m}: {html.escape(c)}</th>" for m in ("ideal", "as-run")
                         for c in _MARGIN_COLUMNS)
        margin_rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                              for row in self.margin_table())
        legend = "".join(f"<li><b>{m}</b>: {html.escape(_MODEL_TEXT[m])}</li>" for m in MODELS)
        margins = (f"<h2>Margins at every loop-breaking point</h2><ul>{legend}</ul>"
                   f"<p>Unbounded margins: inf; -: not a point of that model.</p>"
                   f"<table><tr><th>point</th>{header}</tr>{margin_rows}</table>"
                   ) if self.data.get("margins") else ""
        return f"""<!doctype html><html><head><meta charset="utf-8">
<title>EduBal verification: {html.escape(self.spec.name)}</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px}} tr.ok td:nth-child(4){{color:#1a7f37}}
tr.bad td:nth-child(4){{color:#cf222e;font-weight:bold}} img{{max-width:640px}}</style></head>
<body><h1>EduBal verification: {html.escape(self.spec.name)} - {verdict}</h1>
<p>Firmware judged: {html.escape(self._firmware_text())}</p>
<table><tr><th>requirement</th><th>value</th><th>limit</th><th>verdict</th><th>detail</th></tr>
{rows}</table>{margins}{figures}</body></html>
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


_MARGIN_COLUMNS = ("GM lower [dB]", "GM upper [dB]", "PM [deg]", "delay [s]", "disk")


def _num(x, pattern: str, none: str = "inf") -> str:
    """A table cell: ``none`` for an unbounded (null) margin."""
    return none if x is None else pattern.format(x)


def _fmt(x: float, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x + 0.0:.4g}{unit}"  # + 0.0 turns -0 into 0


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


def _figures(result, nyquist: dict, law, designed, mc, params, out: Path, roa_check=None) -> dict:
    """Nyquist, Monte Carlo margin histograms, stability map, region-of-attraction slice."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.margins import frequency_grid, loop_response
    from ..analysis.robustness import Uncertain, stability_map

    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    name = result.spec.name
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

    if roa_check is not None:
        from ..analysis.roa import plot_roa_slice

        fig, ax = plt.subplots(figsize=(6, 4.5))
        plot_roa_slice(roa_check, ax)
        ax.set_title(f"{name}: region of attraction, slice phi = phi_d = 0", fontsize=9)
        fig.tight_layout()
        _save(fig, out, f"{name}_roa_slice.png")
        plt.close(fig)
        figures["Region of attraction: certified set, simulated boundary, samples"] = \
            f"{name}_roa_slice.png"
    return figures

