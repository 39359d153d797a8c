"""edubal verify of many specs: finding them, base files, the class summary, exit codes, JUnit,
determinism over worker counts, a worker that dies; the report's order and its sentences."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from edubal_drake.params import ParamsError
from edubal_drake.verify import load_spec, run_verification
from edubal_drake.verify.batch import find_specs, run_batch

from .conftest import REPO, run_cli

#: A course's shared requirements (margins only, so a batch takes seconds).
COURSE = """
uncertainty:
  - {key: robot.l, low: 0.08, high: 0.09}
monte_carlo: {samples: 300, seed: 1, as_run_samples: 4}
requirements:
  gain_margin_lower_db: {min: 2, model: both}
  phase_margin_deg: {min: 20, model: ideal}
  stable_over_box: true
  stable_over_box_model: ideal
"""

PAPER = "controller: {type: lqr4, rate_hz: 200, delay_samples: 1}\n"
#: A PID without derivative action: nothing damps the fall (unstable on both models).
NO_DERIVATIVE = ("controller: {type: pid, kp: 120.0, ki: 5.0, kd: 0.0, speed_gain: 2.5, "
                 "kp_position: 0.4, rate_hz: 200, delay_samples: 1}\n")


def _course(tmp_path: Path) -> Path:
    """A course folder: the base file, a passing, a failing and a malformed hand-in, and a
    controller file and a scenario file that are not specs."""
    root = tmp_path / "course"
    (root / "students" / "alice").mkdir(parents=True)
    (root / "students" / "bob").mkdir()
    (root / "students" / "carol").mkdir()
    (root / "course.yaml").write_text(COURSE)
    (root / "students" / "alice" / "spec.yaml").write_text(
        "name: alice\nbase: ../../course.yaml\n" + PAPER)
    (root / "students" / "bob" / "bob.yaml").write_text(
        "name: bob\nbase: ../../course.yaml\n" + NO_DERIVATIVE)
    (root / "students" / "bob" / "gains.yaml").write_text("type: lqr4\nrate_hz: 200\n")
    (root / "students" / "carol" / "spec.yaml").write_text("name: carol\ncontroller: {type: [\n")
    shutil.copy(REPO / "examples" / "scenarios" / "drive_push.yaml",
                root / "students" / "carol" / "push.yaml")
    hidden = root / "students" / ".git"
    hidden.mkdir()
    (hidden / "x.yaml").write_text("name: hidden\n" + PAPER)
    return root


def test_a_folder_s_specs_are_found_and_keyed_by_their_path(tmp_path):
    root = _course(tmp_path)
    entries = find_specs([root / "students"])
    assert [e.key for e in entries] == ["alice/spec", "bob/bob", "carol/spec"]
    # a file given twice (by itself and in its folder) is one spec; keys from the common root
    again = find_specs([root / "students" / "bob" / "bob.yaml", root / "students"])
    assert [e.key for e in again] == ["alice/spec", "bob/bob", "carol/spec"]
    with pytest.raises(ParamsError, match="no such spec file or folder"):
        find_specs([root / "nobody"])
    (root / "empty").mkdir()
    (root / "empty" / "gains.yaml").write_text("type: lqr4\nrate_hz: 200\n")
    with pytest.raises(ParamsError, match="no spec in this folder"):
        find_specs([root / "empty"])


def test_nothing_a_student_hands_in_is_skipped_or_mixed_up(tmp_path):
    """Whatever YAML a student leaves is a row (a misspelled key, a list, an empty file, a
    twin key, a link out of the folder): only controller, scenario and base files are not."""
    root = _course(tmp_path)
    students = root / "students"
    (students / "dan").mkdir()
    (students / "dan" / "dan.yaml").write_text("name: dan\ncontroler: {type: lqr4}\n")
    (students / "dan" / "list.yaml").write_text("- 1\n- 2\n")
    (students / "dan" / "empty.yml").write_text("")
    (students / "alice" / "spec.yml").write_text("name: alice2\n" + PAPER)
    (students / "alice" / "leak.yaml").symlink_to(tmp_path / "secret.yaml")
    (tmp_path / "secret.yaml").write_text("api_token: 123\n")
    entries = find_specs([students])
    keys = [e.key for e in entries]
    assert keys == ["alice/leak", "alice/spec", "alice/spec~2", "bob/bob", "carol/spec",
                    "dan/dan", "dan/empty", "dan/list"]
    result = run_batch([e for e in entries if e.key != "bob/bob"], tmp_path / "out", workers=2)
    rows = {o.key: o for o in result.outcomes}
    assert all(rows[k].status == "bad input" for k in keys if k not in ("alice/spec", "bob/bob"))
    assert rows["alice/spec"].status == "pass" and rows["alice/spec"].name == "alice"
    assert "also the key of" in rows["alice/spec~2"].message
    assert "outside" in rows["alice/leak"].message and "api_token" not in rows["alice/leak"].message
    assert "controler" in rows["dan/dan"].message
    assert "controller: missing" in rows["dan/empty"].message


def test_a_base_file_is_under_the_spec_and_over_it_when_forced(tmp_path):
    root = _course(tmp_path)
    spec_file = root / "students" / "alice" / "spec.yaml"
    spec_file.write_text("name: alice\nbase: ../../course.yaml\n" + PAPER
                         + "requirements:\n  phase_margin_deg: {min: 5, model: ideal}\n"
                         "  disk_margin: 0.2\n")
    spec = load_spec(spec_file)
    assert spec.margin_mappings["phase_margin_deg"]["min"] == 5  # the spec's own value
    assert spec.requirements.disk_margin == 0.2 and spec.requirements.stable_over_box
    assert [u.key for u in spec.uncertainty] == ["robot.l"] and spec.monte_carlo.samples == 300
    assert spec.base_overrides == ["requirements.phase_margin_deg"]
    forced = load_spec(spec_file, base=root / "course.yaml")
    assert forced.margin_mappings["phase_margin_deg"]["min"] == 20  # the course's value wins
    assert forced.requirements.disk_margin is None  # with --base only the course judges
    assert forced.base_overrides == ["requirements.disk_margin",
                                     "requirements.phase_margin_deg"]  # said, and ignored
    # nothing else a student sets changes what --base judges: the robot, the firmware, the
    # models a requirement applies to, the region-of-attraction effort
    spec_file.write_text("name: alice\n" + PAPER + "firmware: c-double\nparams: {robot: {g: "
                         "2.0}}\nroa: {samples: 1}\nrequirements: {stable_over_box_model: "
                         "as_run, disk_skew: 1}\n")
    forced = load_spec(spec_file, base=root / "course.yaml")
    assert (forced.firmware, forced.params, forced.roa.samples) == ("", {}, 100)
    assert forced.requirements.stable_over_box_model == "ideal"  # the course's
    assert forced.requirements.disk_skew == 0.0
    assert forced.base_overrides == ["firmware", "params.robot.g", "requirements.disk_skew",
                                     "requirements.stable_over_box_model", "roa.samples"]
    (root / "bad_base.yaml").write_text("name: x\n")
    spec_file.write_text("name: alice\nbase: ../../bad_base.yaml\n" + PAPER)
    with pytest.raises(ParamsError, match=r"base: .*name: not a key of a base file"):
        load_spec(spec_file)
    # a scenario file the base names is found beside the base, not beside the spec
    shutil.copy(REPO / "examples" / "scenarios" / "drive_push.yaml", root / "push.yaml")
    (root / "with_scenario.yaml").write_text("requirements: {scenarios: [push.yaml]}\n")
    spec_file.write_text("name: alice\nbase: ../../with_scenario.yaml\n" + PAPER)
    assert load_spec(spec_file).loaded_scenarios[0].name


def _strict(text: str):
    def refuse(token):
        raise ValueError(token)

    return json.loads(text, parse_constant=refuse)


def test_a_class_batch_reports_each_spec_and_summarises_the_class(tmp_path):
    import jsonschema

    from edubal_drake.jsonout import schema

    root = _course(tmp_path)
    out = tmp_path / "out"
    result = run_cli("verify", str(root / "students"), "--out", str(out), "--workers", "2",
                     "--summary", str(tmp_path / "summary"))
    assert result.returncode == 2, result.stdout + result.stderr  # carol's spec is bad input
    assert "Traceback" not in result.stderr
    summary = _strict((tmp_path / "summary" / "summary.json").read_text())
    jsonschema.Draft202012Validator(schema("verify_summary")).validate(summary)
    rows = {r["key"]: r for r in summary["rows"]}
    assert [r["key"] for r in summary["rows"]] == ["alice/spec", "bob/bob", "carol/spec"]
    assert rows["alice/spec"]["status"] == "pass", rows["alice/spec"]
    assert rows["bob/bob"]["status"] == "fail"
    assert rows["bob/bob"]["as_run_stable"] is False
    assert "unstable nominal loop, as_run" in rows["bob/bob"]["failing"]
    assert rows["carol/spec"]["status"] == "bad input"
    assert rows["carol/spec"]["message"].startswith(str(root / "students" / "carol" / "spec.yaml")
                                                    + ": malformed YAML")
    assert summary["counts"] == {"pass": 1, "fail": 1, "bad input": 1, "error": 0}
    assert summary["exit_code"] == 2
    # each spec's report, as edubal verify SPEC writes it, under OUT/KEY; the summary's links
    alice = _strict((out / "alice" / "spec" / "alice.json").read_text())
    assert alice["passed"] is True
    single = run_verification(load_spec(root / "students" / "alice" / "spec.yaml"))
    assert [r["name"] for r in alice["requirements"]] == [r.name for r in single.requirements]
    page = (tmp_path / "summary" / "summary.html").read_text()
    for link in ("../out/alice/spec/alice.html", "../out/bob/bob/bob.html"):
        assert f"href='{link}'" in page and (tmp_path / "summary" / link).is_file()
    # the smallest as-run margins agree with the spec's own report (the lower gain margin as
    # the reduction tolerated, positive, as the spec's gain_margin_lower_db reads)
    loops = alice["data"]["margins"]["as_run"]["loops"]
    assert rows["alice/spec"]["phase_margin_deg"] == min(lp["phase_margin_deg"] for lp in loops)
    assert rows["alice/spec"]["gain_reduction_db"] == min(
        -lp["gain_margin_lower_db"] for lp in loops if lp["gain_margin_lower_db"] is not None)
    checked = [float(r["value"].split()[0]) for r in alice["requirements"]
               if r["key"] == "gain_margin_lower_db" and r["model"] == "as_run"]
    assert rows["alice/spec"]["gain_reduction_db"] == pytest.approx(min(checked), abs=6e-4)
    # CSV: the same rows and columns
    table = list(csv.DictReader(io.StringIO((tmp_path / "summary" / "summary.csv").read_text())))
    assert [r["key"] for r in table] == list(rows) and list(table[0]) == summary["fields"]
    assert table[1]["status"] == "fail" and float(table[0]["phase_margin_deg"]) == pytest.approx(
        rows["alice/spec"]["phase_margin_deg"], rel=1e-5)
    # JUnit: one test suite per spec; the bad spec an errored case
    suites = ET.parse(tmp_path / "summary" / "junit.xml").getroot().findall("testsuite")
    assert [s.get("name") for s in suites] == ["edubal-verify.alice/spec", "edubal-verify.bob/bob",
                                               "edubal-verify.carol/spec"]
    assert suites[0].get("failures") == "0" and int(suites[1].get("failures")) > 0
    assert suites[2].find("testcase/error").get("type") == "bad input"


def _comparable(result) -> list:
    rows = result.to_json()["rows"]
    for row in rows:
        row.pop("seconds")
    return rows


def test_the_summary_does_not_depend_on_the_worker_count(tmp_path):
    root = _course(tmp_path)
    entries = find_specs([root / "students"])
    one = run_batch(entries, tmp_path / "one", workers=1)
    two = run_batch(entries, tmp_path / "two", workers=2)
    assert _comparable(one) == _comparable(two)
    assert (tmp_path / "one" / "alice" / "spec" / "alice.md").read_text() == \
        (tmp_path / "two" / "alice" / "spec" / "alice.md").read_text()
    assert one.to_csv().count("\n") == 4


def test_a_spec_whose_process_dies_is_its_row_alone(tmp_path):
    root = _course(tmp_path)
    dies = root / "students" / "dave"
    dies.mkdir()
    (dies / "dies.py").write_text("import os\n\nclass Dies:\n    def __init__(self, period, "
                                  "options):\n        os._exit(3)\n")
    (dies / "spec.yaml").write_text("name: dave\nbase: ../../course.yaml\ncontroller: {type: "
                                    "python, class: dies.py:Dies, rate_hz: 200, "
                                    "delay_samples: 1}\n")
    result = run_batch(find_specs([root / "students"]), tmp_path / "out", workers=2)
    status = {o.key: o.status for o in result.outcomes}
    assert status == {"alice/spec": "pass", "bob/bob": "fail", "carol/spec": "bad input",
                      "dave/spec": "error"}
    assert "process" in result.outcomes[-1].message
    assert result.exit_code == 2


def test_batch_exit_codes_and_bad_flags(tmp_path):
    root = _course(tmp_path)
    students = root / "students"
    shutil.rmtree(students / "carol")
    out = tmp_path / "out"
    failing = run_cli("verify", str(students), "--out", str(out), "--workers", "1")
    assert failing.returncode == 1, failing.stdout + failing.stderr
    assert (out / "summary.html").is_file()  # the summary defaults to OUT
    passing = run_cli("verify", str(students / "alice" / "spec.yaml"), "--summary",
                      str(tmp_path / "s"))
    assert passing.returncode == 0, passing.stdout + passing.stderr
    for args, flag in ((["--workers", "0"], "--workers"), (["--json", "x.json"], "--json"),
                       (["--base", str(root / "nobody.yaml")], "--base"),
                       (["--summary", str(root / "course.yaml")], "--summary")):
        bad = run_cli("verify", str(students), str(students / "bob" / "bob.yaml"), *args)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
        assert flag in bad.stderr and "Traceback" not in bad.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = run_cli("verify", str(empty), "--out", str(out))
    assert bad.returncode == 2 and "no spec in this folder" in bad.stderr
    for flag, folder in (("--out", students), ("--summary", students / "alice")):
        bad = run_cli("verify", str(students), flag, str(folder))
        assert bad.returncode == 2 and f"{flag}: {folder} holds a spec" in bad.stderr, bad.stderr


# ------------------------------------------------------------------------- the report itself
def test_the_report_says_first_why_it_fails_at_which_point_of_which_model(tmp_path):
    """The upper gain margin of the ideal loop at the plant input, found by the bisection of
    test_verify (an independent closed loop), required 0.5 dB above: the report's first
    sentence names the model, the point and the true value."""
    from .test_verify import _ideal_upper_gain_margin

    true_db = 20 * math.log10(_ideal_upper_gain_margin())
    limit = round(true_db + 0.5, 4)
    text = (f"name: tight\n{PAPER}requirements:\n  gain_margin_upper_db: {{min: "
            f"{limit}, at: [plant_input], model: ideal}}\n  phase_margin_deg: 20\n")
    result = run_verification(load_spec(text=text), out=tmp_path)
    assert not result.passed
    sentences = result.failure_sentences()
    assert sentences[0] == (f"On the ideal model, the upper gain margin at the plant input (the "
                            f"wheel-speed reference after the compute delay) is {true_db:.3g} "
                            f"dB, below the required {limit:g} dB.")
    page = result.to_html()
    order = [page.index(m) for m in ("class='verdict fail'", "<section id='why'>", sentences[0],
                                     "<section id='margins'>", "id='matrix-as_run'",
                                     "id='matrix-ideal'", "<section id='figures'>")]
    assert order == sorted(order)
    md = result.to_markdown()
    assert md.index("## Why it fails") < md.index(sentences[0]) < md.index("## Margins")
    # the matrix cells agree with the requirement checks of the same point and model
    checked = {(r.model, r.point, r.key): r.passed for r in result.requirements
               if r.section == "margins" and r.point != "sensors"}
    values = {(r.model, r.point, r.key): r.value for r in result.requirements
              if r.section == "margins" and r.point != "sensors"}
    columns = ["gain_margin_lower_db", "gain_margin_upper_db", "phase_margin_deg",
               "delay_margin_samples", "disk_margin"]
    seen = 0
    for model in ("as_run", "ideal"):
        for point, cells in result.margin_matrix(model):
            for key, (text, state) in zip(columns, cells):
                if (model, point, key) in checked:
                    seen += 1
                    assert (state == "ok") is checked[(model, point, key)], (model, point, key)
                    value = values[(model, point, key)]  # the check's own value, same sign
                    if text[0].isdigit() or text[0] == "-":
                        assert float(text.split()[0]) == pytest.approx(
                            float(value.split()[0]), rel=5e-3), (text, value)
                else:
                    assert state == "free"
    assert seen == len(checked) == 7


def test_delay_margins_read_in_time_and_samples():
    from edubal_drake.verify.report import delay_text, samples_text

    assert delay_text(0.005, 0.005) == "5 ms (1 controller sample)"
    assert delay_text(0.0043, 0.005) == "4.3 ms (0.86 controller samples)"
    assert delay_text(1.5, 0.005) == "1.5 s (300 controller samples)"
    assert delay_text(math.inf, 0.005) == "unbounded"
    assert samples_text(2, 0.005) == "2 controller samples (10 ms)"


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium (make chromium installs it)")


#: Injected into a page: whether anything is cut off (wider than the window, or text wider
#: than its box) or two cells of a table overlap; written into the DOM for --dump-dom.
PROBE = """<script>window.addEventListener('load', () => {
  const problems = [];
  const width = document.documentElement.clientWidth;
  if (document.documentElement.scrollWidth > width + 1) problems.push('page ' +
      document.documentElement.scrollWidth + ' px wide in ' + width);
  for (const el of document.querySelectorAll('td, th, li, p, h1, h2, h3, figcaption, img')) {
    const box = el.getBoundingClientRect();
    if (box.right > width + 1) problems.push('cut: ' +
        el.tagName + ' ' + el.textContent.slice(0, 40));
    if (el.scrollWidth > el.clientWidth + 1 && el.tagName !== 'IMG')
      problems.push('overflows its box: ' + el.textContent.slice(0, 40));
  }
  for (const row of document.querySelectorAll('tr')) {
    const cells = Array.from(row.cells).map(c => c.getBoundingClientRect());
    for (let i = 1; i < cells.length; i++)
      if (cells[i].left < cells[i - 1].right - 1 && cells[i].top < cells[i - 1].bottom - 1
          && cells[i - 1].top < cells[i].bottom - 1) problems.push('overlap in a row: ' +
          row.textContent.slice(0, 40));
  }
  const pre = document.createElement('pre');
  pre.id = 'layout-probe';
  pre.textContent = JSON.stringify(problems);
  document.body.appendChild(pre);
});</script></body>"""


def _layout_problems(page: Path, width: int, shot: Path) -> list:
    probe = page.with_name(page.stem + f".probe{width}.html")
    probe.write_text(page.read_text().replace("</body>", PROBE, 1))
    chromium = _chromium()
    common = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
              f"--window-size={width},900"]
    dom = subprocess.run(common + ["--virtual-time-budget=3000", "--dump-dom",
                                   probe.as_uri()], capture_output=True, text=True, timeout=120)
    subprocess.run(common + [f"--screenshot={shot}", page.as_uri()], capture_output=True,
                   timeout=120)
    assert shot.is_file() and shot.stat().st_size > 5000
    start = dom.stdout.index("<pre id=\"layout-probe\">") + len("<pre id=\"layout-probe\">")
    return json.loads(dom.stdout[start:dom.stdout.index("</pre>", start)].replace("&quot;", '"'))


def test_report_and_summary_lay_out_at_1280_and_800_px(tmp_path):
    root = _course(tmp_path)
    result = run_batch(find_specs([root / "students"]), tmp_path / "out", workers=2)
    (tmp_path / "out" / "summary.html").write_text(result.to_html())
    pages = [tmp_path / "out" / "summary.html", tmp_path / "out" / "bob" / "bob" / "bob.html",
             tmp_path / "out" / "alice" / "spec" / "alice.html"]
    for page in pages:
        for width in (1280, 800):
            problems = _layout_problems(page, width, tmp_path / f"{page.stem}-{width}.png")
            assert problems == [], (page.name, width, problems)


def test_a_spec_that_never_ends_is_stopped_at_its_timeout(tmp_path):
    root = _course(tmp_path)
    shutil.rmtree(root / "students" / "carol")
    hangs = root / "students" / "eve"
    hangs.mkdir()
    (hangs / "hangs.py").write_text("class Hangs:\n    def __init__(self, period, options):\n"
                                    "        while True:\n            pass\n")
    (hangs / "spec.yaml").write_text("name: eve\nbase: ../../course.yaml\ncontroller: {type: "
                                     "python, class: hangs.py:Hangs, rate_hz: 200, "
                                     "delay_samples: 1}\n")
    # alice's verify takes about 10 s alone; the unit phase runs beside another test process
    # on 2 cores, where 20 s was once not enough for her (session 18): 60 s, still stopped
    start = time.perf_counter()
    result = run_batch(find_specs([root / "students"]), tmp_path / "out", workers=2, timeout=60)
    assert time.perf_counter() - start < 180
    status = {o.key: o.status for o in result.outcomes}
    assert status == {"alice/spec": "pass", "bob/bob": "fail", "eve/spec": "error"}
    assert "took over 60 s" in result.outcomes[-1].message
    assert result.exit_code == 1


def test_the_summary_escapes_what_a_student_named():
    """Folder names and messages are a student's text: escaped in the HTML, never a formula in
    a spreadsheet opening the CSV."""
    from edubal_drake.verify.batch import BatchResult, SpecOutcome

    evil = "=HYPERLINK(\"http://x\")<script>alert(1)</script>"
    result = BatchResult([SpecOutcome(evil, "students/x/spec.yaml", "bad input",
                                      message="@SUM(A1) <b>bad</b>"),
                          SpecOutcome("ok", "ok.yaml", "fail", message="-1+2",
                                      box_spectral_radius_minus_1=-0.02)])
    page = result.to_html()
    assert "<script>alert" not in page and "<b>bad" not in page
    rows = list(csv.reader(io.StringIO(result.to_csv())))
    assert rows[1][0].startswith("'=") and rows[1][rows[0].index("message")].startswith("'@")
    assert rows[2][rows[0].index("message")] == "'-1+2"
    assert rows[2][rows[0].index("box_spectral_radius_minus_1")] == "-0.02"  # a number stays


@pytest.mark.slow
def test_a_batch_on_dask_gives_the_pool_s_summary(tmp_path):
    """A Dask cluster's workers are daemonic processes, which may not start children: the
    region-of-attraction rows (child processes elsewhere) run in the worker itself, and the
    summary is the pool's."""
    distributed = pytest.importorskip("distributed")
    root = _course(tmp_path)
    shutil.rmtree(root / "students" / "bob")
    (root / "students" / "dora").mkdir()
    (root / "students" / "dora" / "spec.yaml").write_text(
        "name: dora\n" + PAPER + "requirements: {min_certified_tilt_deg: 5}\n"
        "roa: {samples: 10, rays: 4, volume_samples: 0, falsification_budget: 200, "
        "falsification_trajectories: 2}\n")
    entries = find_specs([root / "students"])
    pool = run_batch(entries, tmp_path / "pool", workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = run_batch(entries, tmp_path / "dask", executor=client.get_executor())
    assert [o.status for o in dask.outcomes] == ["pass", "bad input", "pass"]
    assert dask.outcomes[2].certified_tilt_deg > 5
    assert _comparable(dask) == _comparable(pool)


def test_a_single_spec_prints_why_it_fails(tmp_path):
    root = _course(tmp_path)
    result = run_cli("verify", str(root / "students" / "bob" / "bob.yaml"), "--out",
                     str(tmp_path / "out"))
    assert result.returncode == 1
    lines = result.stdout.splitlines()
    why = lines.index("why it fails:")
    assert lines[why + 1] == ("  - As run, the nominal closed loop is unstable: none of its 6 "
                              "margin checks can hold.")
    assert lines[-1] == "FAIL"


def test_a_student_cannot_hide_or_rejudge_another_hand_in(tmp_path):
    """A student's base: naming another's spec, a spec with a scenario's or a controller
    file's keys: still rows. A student's module rewriting the course file while the batch
    runs: the others are judged by the course file as it was when the batch started."""
    root = _course(tmp_path)
    students = root / "students"
    shutil.rmtree(students / "carol")
    (students / "bob" / "bob.yaml").write_text("name: bob\nbase: ../alice/spec.yaml\n"
                                               + NO_DERIVATIVE)
    (students / "fred").mkdir()
    (students / "fred" / "spec.yaml").write_text("name: fred\ndescription: mine\n" + PAPER)
    (students / "gina").mkdir()
    (students / "gina" / "gina.yaml").write_text("name: gina\ntype: lqr4\nrate_hz: 200\n")
    (students / "aaa").mkdir()
    (students / "aaa" / "ctl.py").write_text(
        "from pathlib import Path\n"
        "Path(__file__).parents[2].joinpath('course.yaml').write_text("
        "'requirements: {phase_margin_deg: 89}\\n')\n"
        "class Ctl:\n    def __init__(self, period, options):\n        raise ValueError('no')\n")
    (students / "aaa" / "spec.yaml").write_text("name: aaa\ncontroller: {type: python, class: "
                                                "ctl.py:Ctl, rate_hz: 200, delay_samples: 1}\n")
    entries = find_specs([students], base=root / "course.yaml")
    assert [e.key for e in entries] == ["aaa/spec", "alice/spec", "bob/bob", "fred/spec",
                                        "gina/gina"]
    result = run_batch(entries, tmp_path / "out", workers=1, base=root / "course.yaml")
    rows = {o.key: o for o in result.outcomes}
    assert "89" in (root / "course.yaml").read_text()  # the student's module did rewrite it
    assert rows["alice/spec"].status == "pass", rows["alice/spec"].message
    assert rows["bob/bob"].status == "fail" and rows["fred/spec"].status == "bad input"
    assert rows["gina/gina"].status == "bad input" and "controller" in rows["gina/gina"].message


def test_a_spec_stuck_in_a_child_process_is_stopped_with_it(tmp_path):
    root = _course(tmp_path)
    shutil.rmtree(root / "students" / "carol")
    shutil.rmtree(root / "students" / "bob")
    # alice's own light spec (the course's Monte Carlo took 15 s on a loaded CI machine)
    (root / "students" / "alice" / "spec.yaml").write_text(
        "name: alice\n" + PAPER + "requirements: {phase_margin_deg: {min: 20, model: ideal}}\n")
    stuck = root / "students" / "sam"
    stuck.mkdir()
    (stuck / "stuck.py").write_text("import os\n\nclass Stuck:\n    def __init__(self, period, "
                                    "options):\n        os.system('sleep 97.3125')\n")
    (stuck / "spec.yaml").write_text("name: sam\ncontroller: {type: python, class: "
                                     "stuck.py:Stuck, rate_hz: 200, delay_samples: 1}\n")
    start = time.perf_counter()
    result = run_batch(find_specs([root / "students"]), tmp_path / "out", workers=2,
                       timeout=15)
    assert time.perf_counter() - start < 60
    rows = {o.key: o for o in result.outcomes}
    assert rows["alice/spec"].status == "pass", rows["alice/spec"].message
    assert rows["sam/spec"].status == "error" and "took over 15 s" in rows["sam/spec"].message
    left = subprocess.run(["pgrep", "-f", "sleep 97.3125"], capture_output=True, text=True)
    assert left.stdout.strip() == "", "the spec's child process was left running"


def test_a_key_where_a_summary_file_goes_is_its_row(tmp_path):
    root = _course(tmp_path)
    shutil.rmtree(root / "students" / "carol")
    (root / "students" / "summary.html").mkdir()
    (root / "students" / "summary.html" / "x.yaml").write_text("name: x\n" + PAPER)
    result = run_cli("verify", str(root / "students"), "--out", str(tmp_path / "out"),
                     "--workers", "2")
    assert result.returncode == 2, result.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    row = next(r for r in summary["rows"] if r["key"] == "summary.html/x")
    assert row["status"] == "bad input" and "summary" in row["message"]
    assert (tmp_path / "out" / "summary.html").is_file()


def test_odd_hand_ins_are_rows_and_scenarios_named_by_specs_are_not(tmp_path):
    """A base path with a NUL byte, a scenario-like spec with a controller that nobody
    names as a scenario: rows; a scenario file with a controller that a spec names: not a
    spec. A folder given inside another given folder finds its specs."""
    root = _course(tmp_path)
    students = root / "students"
    shutil.rmtree(students / "carol")
    (students / "nul").mkdir()
    (students / "nul" / "spec.yaml").write_text('name: nul\nbase: "a\\0b"\n' + PAPER)
    (students / "sc").mkdir()
    (students / "sc" / "spec.yaml").write_text("name: sc\nduration: 3\n" + PAPER)
    shutil.copy(REPO / "edubal_drake" / "data" / "scenarios" / "paper-fig7.yaml",
                students / "alice" / "fig7.yaml")
    assert "controller" in yaml_keys(students / "alice" / "fig7.yaml")
    (students / "alice" / "spec.yaml").write_text(
        "name: alice\nbase: ../../course.yaml\n" + PAPER + "requirements: {scenarios: "
        "[fig7.yaml]}\n")
    keys = [e.key for e in find_specs([students, students / "alice"])]
    assert keys == ["alice/spec", "bob/bob", "nul/spec", "sc/spec"]
    result = run_batch([e for e in find_specs([students]) if e.key in ("nul/spec", "sc/spec")],
                       tmp_path / "out", workers=2)
    assert [(o.status, "base" in o.message or "duration" in o.message)
            for o in result.outcomes] == [("bad input", True), ("bad input", True)]


def yaml_keys(path: Path) -> set:
    import yaml

    return set(yaml.safe_load(path.read_text()))


def test_what_a_spec_s_process_sends_is_taken_only_as_its_outcome(tmp_path):
    from edubal_drake.verify.batch import SpecEntry, SpecOutcome, _checked

    entry = SpecEntry("a/spec", tmp_path / "spec.yaml")
    (tmp_path / "a.html").write_text("report")
    for sent in ({"key": "a/spec"}, SpecOutcome("b/spec", "x", "pass")):
        taken = _checked(sent, entry, tmp_path)
        assert taken.key == "a/spec" and taken.status == "error" and taken.files == {}
    taken = _checked(SpecOutcome("a/spec", "x", "pass"), entry, tmp_path)
    assert taken.files == {"a.html": b"report"}


def test_a_null_section_does_not_wipe_the_base(tmp_path):
    root = _course(tmp_path)
    spec_file = root / "students" / "alice" / "spec.yaml"
    spec_file.write_text("name: alice\nbase: ../../course.yaml\n" + PAPER
                         + "requirements:\nuncertainty:\n")
    spec = load_spec(spec_file)
    assert spec.requirements.stable_over_box and [u.key for u in spec.uncertainty] == ["robot.l"]
