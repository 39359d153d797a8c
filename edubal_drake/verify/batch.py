"""``edubal verify`` of many specs at once (a course's hand-ins): find them, verify each on a
process pool or on Dask, and summarise the class.

Every spec is verified as ``edubal verify SPEC`` would verify it alone; its report files go to
``OUT/KEY/`` where ``KEY`` is the spec's path relative to the batch's root (the common folder
of the inputs), without its suffix. A spec that is bad input, or whose verification fails
with an error, is a row of the summary saying so; it never stops the others.

The summary (:class:`BatchResult`) is the same whatever the worker count: rows in the order
of their keys, no field but ``seconds`` depending on the run.
"""

from __future__ import annotations

import csv
import dataclasses as dc
import html
import io
import math
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import Executor
from pathlib import Path
from typing import Iterable, Sequence

from ..params import ParamsError, read_yaml_file

__all__ = ["SpecEntry", "SpecOutcome", "BatchResult", "find_specs", "is_spec_file",
           "verify_entry", "run_batch", "STATUSES", "MAX_SPECS"]

#: A row's verdict: every requirement holds, one fails, the spec is bad input, or its
#: verification stopped with an error (a bug to report, or a process that died).
STATUSES = ("pass", "fail", "bad input", "error")

#: The most specs one batch takes.
MAX_SPECS = 5000

@dc.dataclass(frozen=True)
class SpecEntry:
    """A spec of a batch: its unique ``key`` (its path relative to the batch's root, no
    suffix, ``/``-separated), its ``path``, and what is wrong with it before it is read
    (``problem``: a row of bad input; empty: nothing)."""

    key: str
    path: Path
    problem: str = ""
    #: The spec's text, read when it was found (a worker verifies this text, whatever a
    #: student's code does to the file meanwhile); None: not read (a ``problem`` row).
    text: str | None = dc.field(default=None, repr=False)


#: Keys a scenario file has (its dataclass's fields), and those only a scenario has.
_SCENARIO_FIELDS = {"name", "description", "duration", "plant", "armed", "params", "initial",
                    "ground", "disturbances", "sensor_faults", "commands", "criteria",
                    "controller"}
_SCENARIO_ONLY = _SCENARIO_FIELDS - {"name", "description", "params", "controller"}
#: Keys a spec has that a controller file has not.
_NOT_CONTROLLER = {"name", "controller", "base", "firmware", "params", "uncertainty",
                   "monte_carlo", "roa", "requirements"}


def _yaml_of(path: Path):
    """The parsed file, or None when it is not YAML (or not readable)."""
    import yaml

    try:
        if not Path(path).is_file():  # a folder, a FIFO, a device: never opened
            return None
        with open(path, "rb") as f:
            return yaml.safe_load(f.read(1_000_001))
    except (OSError, ValueError, UnicodeDecodeError, yaml.YAMLError, RecursionError):
        return None


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths are one file (False for a path that is not one: a NUL byte)."""
    try:
        return os.path.realpath(a) == os.path.realpath(b)
    except (ValueError, OSError):
        return False


def _scenario_files(data, folder: Path) -> list:
    """The scenario files a spec's or a base's requirements name, resolved from ``folder``."""
    req = data.get("requirements") if isinstance(data, dict) else None
    if not isinstance(req, dict):
        return []
    names = list(req.get("scenarios") or []) if isinstance(req.get("scenarios"), list) else []
    probability = req.get("scenario_success_probability")
    if isinstance(probability, dict):
        names.append(probability.get("scenario"))
    return [folder / n for n in names
            if isinstance(n, str) and n.lower().endswith((".yaml", ".yml")) and "\0" not in n]


def is_spec_file(path: Path, bases: Iterable[Path] = (), scenarios: Iterable[Path] = ()) -> bool:
    """Whether a YAML file of a folder is a spec: every one is, but a controller file (a
    mapping with ``type`` and no spec key), a scenario file (a scenario's keys only, one of
    them a scenario's alone, e.g. ``duration`` or ``criteria``; one with a ``controller``
    only when it is one of ``scenarios``, named by a spec or a base) and a base file (one
    of ``bases`` whose keys are a base's). So a malformed hand-in, a misspelled key or a
    stray file is a row of bad input, never skipped."""
    from .spec import BASE_KEYS

    data = _yaml_of(path)
    if not isinstance(data, dict):
        return True
    keys = set(data)
    if any(_same_file(b, path) for b in bases) and keys <= set(BASE_KEYS):
        return False
    if "type" in keys and not keys & _NOT_CONTROLLER:
        return False
    scenario = keys <= _SCENARIO_FIELDS and bool(keys & _SCENARIO_ONLY)
    if scenario and "controller" in keys:  # a spec, unless a spec or a base names it
        return not any(_same_file(s, path) for s in scenarios)
    return not scenario


def _printable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return text.isprintable()


def find_specs(inputs: Sequence[str | Path], base: str | Path | None = None) -> list[SpecEntry]:
    """The specs of a batch.

    Parameters
    ----------
    inputs
        Spec files, and folders searched recursively (folders starting with ``.`` left
        out); which YAML files are specs: :func:`is_spec_file`.
    base
        The ``--base`` file (not a spec; without it, the files the specs' ``base:`` name).

    Returns
    -------
    list of SpecEntry
        Each spec once, sorted by key (its path relative to the inputs' common folder,
        without the suffix), its text read. A spec whose key is not printable text, or is
        another's (``a.yaml`` and ``a.yml``), or that is a link to a file outside its
        folder, is an entry with a ``problem``.

    Raises
    ------
    ParamsError
        Naming the input when one does not exist, a folder holds no spec, or there are more
        than :data:`MAX_SPECS`.
    """
    if not inputs:
        raise ParamsError("SPEC: give spec files or folders")
    roots, candidates = [], {}
    for raw in inputs:
        path = Path(os.path.abspath(raw))
        if path.is_file():
            roots.append(path.parent)
            candidates.setdefault(path, path.parent)
        elif path.is_dir():
            roots.append(path)
            count = 0
            for candidate in sorted(path.rglob("*")):
                relative = candidate.relative_to(path).parts
                if (candidate.suffix.lower() in (".yaml", ".yml") and candidate.is_file()
                        and not any(part.startswith(".") for part in relative)):
                    candidates.setdefault(candidate, path)
                    count += 1
                    if len(candidates) > 4 * MAX_SPECS:
                        raise ParamsError(f"{raw}: more than {4 * MAX_SPECS} YAML files; "
                                          "split the batch")
            if not count:
                raise ParamsError(f"{raw}: no spec in this folder (no YAML file)")
        else:
            raise ParamsError(f"{raw}: no such spec file or folder; check the path")
    # base files are not specs: --base, or (without it) the files the specs' base: name
    bases = [Path(base)] if base is not None else []
    scenarios = _scenario_files(_yaml_of(Path(base)), Path(base).parent) if base else []
    for candidate in candidates:
        data = _yaml_of(candidate)
        scenarios += _scenario_files(data, candidate.parent)
        if base is None and isinstance(data, dict) and isinstance(data.get("base"), str) \
                and "\0" not in data["base"]:
            bases.append(candidate.parent / data["base"])
            scenarios += _scenario_files(_yaml_of(candidate.parent / data["base"]),
                                         (candidate.parent / data["base"]).parent)
    given = [Path(os.path.abspath(r)) for r in inputs]
    specs = {p: folder for p, folder in candidates.items()
             if p in given or is_spec_file(p, bases, scenarios)}
    for raw in inputs:
        path = Path(os.path.abspath(raw))
        if path.is_dir() and not any(path in spec.parents for spec in specs):
            raise ParamsError(f"{raw}: no spec in this folder (its YAML files are controller, "
                              "scenario or base files)")
    if len(specs) > MAX_SPECS:
        raise ParamsError(f"SPEC: more than {MAX_SPECS} specs; split the batch")
    root = Path(os.path.commonpath(roots))
    entries, seen = [], {}
    for path, folder in sorted(specs.items()):
        key = path.relative_to(root).with_suffix("").as_posix()
        problem = ""
        if not _printable(key):
            key = key.encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")
            key = "".join(c if c.isprintable() else "?" for c in key)
            problem = ("its path holds characters that are not printable text; rename it "
                       "(letters, digits, '-', '_', '.')")
        elif key.casefold() in seen:
            problem = (f"its key {key} is also the key of {seen[key.casefold()]}; rename one "
                       "(keys are paths without .yaml, letter case ignored)")
        elif not Path(os.path.realpath(path)).is_relative_to(os.path.realpath(folder)):
            problem = (f"a link to a file outside {folder.name}/ (not read); copy the spec "
                       "into the folder instead")
        seen.setdefault(key.casefold(), _shown_path(path))
        text = None
        if not problem:
            try:
                text = read_yaml_file(path, "spec file", "check the path")
            except ParamsError as err:
                problem = str(err).replace(str(path) + ": ", "", 1)
        entries.append(SpecEntry(key, path, problem, text))
    taken: set = set()
    for i, entry in enumerate(entries):  # keys unique even for the problem rows: a~2, a~3
        key, n = entry.key, 1
        while key in taken:
            n += 1
            key = f"{entry.key}~{n}"
        taken.add(key)
        entries[i] = dc.replace(entry, key=key)
    return sorted(entries, key=lambda e: e.key)


@dc.dataclass
class SpecOutcome:
    """One row of the class summary (see :data:`SUMMARY_FIELDS` for its columns)."""

    key: str
    path: str
    status: str
    name: str = ""
    controller: str = ""
    message: str = ""
    failing: list = dc.field(default_factory=list)
    requirements: int = 0
    failed: int = 0
    as_run_stable: bool | None = None
    gain_reduction_db: float | None = None
    gain_margin_upper_db: float | None = None
    phase_margin_deg: float | None = None
    delay_margin_s: float | None = None
    disk_margin: float | None = None
    certified_tilt_deg: float | None = None
    certified_tilt_sampled_deg: float | None = None
    box_spectral_radius_minus_1: float | None = None
    stability_probability: float | None = None
    base_overrides: list = dc.field(default_factory=list)
    seconds: float = 0.0
    report: str = ""
    #: Report files (name -> bytes), carried from the worker to the writer; not summarised.
    files: dict = dc.field(default_factory=dict, repr=False)
    #: The spec's JUnit test suite (XML text); not summarised.
    junit: str = dc.field(default="", repr=False)

    def summary(self) -> dict:
        """The row as plain data (no files, no JUnit)."""
        row = dc.asdict(self)
        row.pop("files")
        row.pop("junit")
        return row


#: The columns of the summary, in order (CSV header, JSON keys).
SUMMARY_FIELDS = tuple(f.name for f in dc.fields(SpecOutcome) if f.name not in ("files", "junit"))


#: How a CSV cell a spreadsheet takes for a formula starts.
_FORMULA = ("=", "+", "-", "@", "\t", "\r")

#: The summary's margin columns (the smallest as-run margins).
_MARGIN_FIELDS = ("gain_reduction_db", "gain_margin_upper_db", "phase_margin_deg",
                  "delay_margin_s", "disk_margin")


def _shown_path(path: Path) -> str:
    """A spec's path as the summary shows it: relative to the working folder when inside it."""
    relative = os.path.relpath(path)
    return path.as_posix() if relative.startswith("..") else Path(relative).as_posix()


def _as_run_minima(result) -> dict:
    """The smallest as-run margins over its loop-breaking points (None: unbounded); the
    lower gain margin as the gain reduction tolerated (a positive number of dB, as the
    spec's ``gain_margin_lower_db`` reads)."""
    loops = [lp for lp in result.data.get("margins", {}).get("as_run", {}).get("loops", [])
             if lp.get("stable")]
    out = {}
    for field, key, sign in (("gain_reduction_db", "gain_margin_lower_db", -1.0),
                             ("gain_margin_upper_db", "gain_margin_upper_db", 1.0),
                             ("phase_margin_deg", "phase_margin_deg", 1.0),
                             ("delay_margin_s", "delay_margin_s", 1.0),
                             ("disk_margin", "disk_margin", 1.0)):
        finite = [sign * lp[key] for lp in loops if lp.get(key) is not None]
        out[field] = min(finite) if finite else None
    return out


def _outcome(entry: SpecEntry, spec, result, seconds: float, files: dict) -> SpecOutcome:
    data = result.data
    roa = data.get("region_of_attraction") or {}
    sampled = data.get("region_of_attraction_sampled") or {}
    box = [v["measure"] for k in ("worst_case", "as_run_box") if (v := data.get(k))]
    loops = data.get("margins", {}).get("as_run", {}).get("loops", [])
    probability = [v["stability_probability"] for k in ("monte_carlo", "as_run_monte_carlo")
                   if (v := data.get(k)) and spec.requirements.min_stability_probability is not None]
    return SpecOutcome(
        key=entry.key, path=_shown_path(entry.path), status="pass" if result.passed else "fail",
        name=spec.name, controller=data.get("controller", {}).get("type", ""),
        message="every requirement holds" if result.passed else
        result.failure_sentences()[0], failing=result.failing_brief(),
        requirements=len(result.requirements),
        failed=sum(not r.passed for r in result.requirements),
        as_run_stable=bool(loops[0]["stable"]) if loops else None, **_as_run_minima(result),
        certified_tilt_deg=roa.get("certified_tilt_deg"),
        certified_tilt_sampled_deg=sampled.get("certified_tilt_deg"),
        box_spectral_radius_minus_1=max(box) if box else None,
        stability_probability=min(probability) if probability else None,
        base_overrides=list(getattr(spec, "base_overrides", [])), seconds=seconds,
        files=files, junit=result.to_junit())


class _SpecTimeout(BaseException):
    """A spec past its time limit (a BaseException: a student's ``except Exception`` does not
    swallow it)."""


def _on_alarm(signum, frame):
    raise _SpecTimeout()


def verify_entry(entry: SpecEntry, firmware: str | None = None, base: str | None = None,
                 timeout: float | None = None, base_data: dict | None = None) -> SpecOutcome:
    """Verify one spec of a batch as ``edubal verify SPEC`` does (run in a worker process):
    its outcome with its report files (Markdown, HTML, JSON, JUnit, figures) as bytes.

    ``timeout``: seconds the spec may take, from loading it to its reports (an ``error``
    row past it); enforced by a timer signal in a process's main thread, where Python code
    runs (a process stuck in compiled code or in a child is stopped by :func:`run_batch`).
    ``base_data``: the ``--base`` file ``base`` already read (:func:`~.spec.load_base`)."""
    import signal
    import threading

    timed = (timeout is not None and hasattr(signal, "setitimer")
             and threading.current_thread() is threading.main_thread())
    if timed:
        previous = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
    start = time.perf_counter()
    try:
        return _verify_entry(entry, firmware, base, base_data, start)
    except _SpecTimeout:
        return SpecOutcome(entry.key, _shown_path(entry.path), "error",
                           message=f"verification stopped: it took over {timeout:g} s "
                           "(--timeout)", seconds=time.perf_counter() - start)
    finally:
        if timed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)


def _verify_entry(entry: SpecEntry, firmware, base, base_data, start: float) -> SpecOutcome:
    import json

    from .checks import run_verification
    from .spec import load_spec

    if entry.problem:
        return SpecOutcome(entry.key, _shown_path(entry.path), "bad input",
                           message=f"{_shown_path(entry.path)}: {entry.problem}")
    try:
        spec = load_spec(entry.path, text=entry.text, firmware=firmware, base=base,
                         require_controller=True, base_data=base_data)
    except ParamsError as err:
        shown = _shown_path(entry.path)
        return SpecOutcome(entry.key, shown, "bad input",
                           message=str(err).replace(str(entry.path), shown),
                           seconds=time.perf_counter() - start)
    try:
        with tempfile.TemporaryDirectory(prefix="edubal-verify-") as folder:
            result = run_verification(spec, Path(folder))
            texts = {f"{spec.name}.md": result.to_markdown(), f"{spec.name}.html": result.to_html(),
                     f"{spec.name}.json": json.dumps(result.to_json(), indent=2,
                                                     allow_nan=False) + "\n",
                     f"{spec.name}.junit.xml": result.to_junit()}
            files = {name: text.encode() for name, text in texts.items()}
            for figure in sorted(Path(folder).iterdir()):
                files.setdefault(figure.name, figure.read_bytes())
    except Exception as err:  # noqa: BLE001 - a row of the summary, not the batch's end
        return SpecOutcome(entry.key, _shown_path(entry.path), "error", name=spec.name,
                           message=f"verification stopped: {err.__class__.__name__}: "
                           + (str(err).splitlines()[0] if str(err) else "")
                           + _REPORT_IT,
                           seconds=time.perf_counter() - start)
    return _outcome(entry, spec, result, time.perf_counter() - start, files)


def _xml_text(text: str) -> str:
    """``text`` with the characters XML 1.0 cannot hold (control characters) as ``?``."""
    return "".join(c if c in "\t\n\r" or (" " <= c <= "\ud7ff") or ("\ue000" <= c <= "\ufffd")
                   or c > "\uffff" else "?" for c in text)


#: The end of an error row's message: whose the error may be.
_REPORT_IT = (" (the controller's own code, or a bug of edubal-drake: if not the first, "
              "please report it with the spec)")


def _died(entry: SpecEntry, why: str) -> SpecOutcome:
    return SpecOutcome(entry.key, _shown_path(entry.path), "error",
                       message=f"verification stopped: {why}{_REPORT_IT}")


def _spec_process(connection, entry, firmware, base, timeout, base_data, staging) -> None:
    """A spec's own process: its process group (so that the spec's whole tree can be
    stopped), the verification, its report files written to ``staging``, the outcome
    (without the files) sent back."""
    import signal

    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the batch stops its specs itself
    try:
        outcome = verify_entry(entry, firmware, base, timeout, base_data)
        for name, content in outcome.files.items():
            Path(staging, name).write_bytes(content)
        outcome.files = {}
    except BaseException as err:  # noqa: BLE001 - reported as this spec's error row
        outcome = _died(entry, f"{err.__class__.__name__}: {err}")
    connection.send(outcome)
    connection.close()


def _stop(process) -> None:
    """Kill a spec's process and everything it started (its process group), then reap it."""
    import signal

    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        if process.is_alive():
            process.kill()
    process.join(5)


def _checked(outcome, entry: SpecEntry, staging: Path):
    """What a spec's process sent, taken only when it is that spec's outcome; its report
    files from ``staging`` (plain file names only)."""
    if not isinstance(outcome, SpecOutcome) or outcome.key != entry.key:
        return _died(entry, "its process sent something else than its outcome")
    files = {}
    for path in sorted(staging.iterdir()) if outcome.status in ("pass", "fail") else ():
        if path.is_file() and not path.is_symlink() and not path.name.startswith("."):
            files[path.name] = path.read_bytes()
    outcome.files = files
    return outcome


def _process_outcomes(entries: list, workers: int, firmware, base, base_data, timeout: float,
                      done) -> dict:
    """Every spec in a fresh spawned process of its own, ``workers`` at a time: a student's
    module cannot change how the next spec is judged, a process that dies is its spec's
    error alone, and a spec past ``timeout`` (+ 10 s for its own timer) is stopped with
    all it started. A process group is killed when its spec ends, whatever is left in it."""
    import multiprocessing
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("spawn")
    queue = list(entries)
    running: dict = {}  # connection -> (process, entry, start, staging)
    outcomes: dict = {}

    def finish(connection, outcome) -> None:
        process, entry, _start, staging = running.pop(connection)
        connection.close()
        _stop(process)
        staging.cleanup()
        outcomes[entry.key] = outcome
        done(outcome)

    try:
        while queue or running:
            while queue and len(running) < workers:
                entry = queue.pop(0)
                staging = tempfile.TemporaryDirectory(prefix="edubal-spec-")
                try:
                    receiver, sender = context.Pipe(duplex=False)
                    process = context.Process(target=_spec_process, daemon=False,
                                              args=(sender, entry, firmware, base, timeout,
                                                    base_data, staging.name))
                    process.start()
                    sender.close()
                except OSError as err:  # no process to be had: that spec's error
                    staging.cleanup()
                    outcomes[entry.key] = _died(entry, f"its process could not start ({err})")
                    done(outcomes[entry.key])
                    continue
                running[receiver] = (process, entry, time.monotonic(), staging)
            if not running:
                continue
            deadline = min(start for _, _, start, _ in running.values()) + timeout + 10.0
            wait(list(running) + [process.sentinel for process, *_ in running.values()],
                 timeout=max(0.0, deadline - time.monotonic()))
            for connection, (process, entry, start, staging) in list(running.items()):
                if connection.poll():
                    try:
                        outcome = _checked(connection.recv(), entry, Path(staging.name))
                    except (EOFError, OSError):  # it died
                        process.join(5)
                        outcome = _died(entry, f"its process died ({_exit_text(process)})")
                    except Exception as err:  # noqa: BLE001 - what it sent does not unpickle
                        outcome = _died(entry, f"its process sent what cannot be read ({err})")
                    finish(connection, outcome)
                elif not process.is_alive():  # gone without a word (the pipe held elsewhere)
                    process.join(5)
                    finish(connection, _died(entry, f"its process died ({_exit_text(process)})"))
                elif time.monotonic() - start > timeout + 10.0:
                    finish(connection, dc.replace(
                        _died(entry, f"it took over {timeout:g} s (--timeout); stopped with "
                                     "every process it started"),
                        seconds=time.monotonic() - start))
    finally:
        for process, _entry, _start, staging in running.values():  # interrupted: stop them
            _stop(process)
            staging.cleanup()
    return outcomes


def _exit_text(process) -> str:
    """How a process ended: ``exit code 3``, ``signal 9``."""
    code = process.exitcode
    if code is None:
        return "still running"
    return f"signal {-code}" if code < 0 else f"exit code {code}"


def _dask_outcomes(entries: list, executor, firmware, base, base_data, timeout, done) -> dict:
    """The specs on a Dask cluster (any ``concurrent.futures`` executor). A worker lost is
    that spec's error; when no spec finished for ``timeout`` + 60 s, the ones left are
    errors (Dask runs them in threads, where no timer signal reaches them)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    futures = {executor.submit(verify_entry, e, firmware, base, timeout, base_data): e
               for e in entries}
    outcomes = {}
    pending = set(futures)
    while pending:
        finished, pending = wait(pending, timeout=timeout + 60.0, return_when=FIRST_COMPLETED)
        if not finished:
            for future in pending:
                future.cancel()
                entry = futures[future]
                outcomes[entry.key] = _died(entry, f"no result from the cluster within "
                                                   f"{timeout + 60.0:g} s")
                done(outcomes[entry.key])
            break
        for future in finished:
            entry = futures[future]
            try:
                outcome = future.result()
                if not isinstance(outcome, SpecOutcome) or outcome.key != entry.key:
                    outcome = _died(entry, "its task returned something else than its outcome")
                outcomes[entry.key] = outcome
            except Exception as err:  # noqa: BLE001 - a worker lost is that spec's error
                outcomes[entry.key] = _died(entry, f"{err.__class__.__name__}: {err}")
            done(outcomes[entry.key])
    return outcomes


@dc.dataclass
class BatchResult:
    """The outcomes of a batch, in the order of their keys."""

    outcomes: list
    seconds: float = 0.0
    #: Local worker processes (0: the specs ran on an executor, e.g. Dask).
    workers: int = 1
    #: The folder of the specs' reports (an outcome's ``report`` is relative to it).
    out: Path = Path(".")
    #: The base file every spec was judged with (``--base``; empty: each spec's own).
    base: str = ""

    @property
    def counts(self) -> dict:
        """The number of specs of each of :data:`STATUSES`."""
        return {s: sum(o.status == s for o in self.outcomes) for s in STATUSES}

    @property
    def exit_code(self) -> int:
        """2 if any spec is bad input, else 1 if any fails or stopped with an error, else 0."""
        counts = self.counts
        if counts["bad input"]:
            return 2
        return 1 if counts["fail"] or counts["error"] else 0

    def to_json(self) -> dict:
        """The summary as strict JSON data (``verify_summary`` schema)."""
        from ..jsonout import strict_json

        return strict_json({"specs": len(self.outcomes), "base": self.base, "counts": self.counts,
                            "exit_code": self.exit_code, "fields": list(SUMMARY_FIELDS),
                            "rows": [o.summary() for o in self.outcomes]})

    def to_csv(self) -> str:
        """The summary as CSV (one row a spec; lists joined by ``; ``; empty: none; a text
        cell that a spreadsheet would take for a formula starts with ``'``)."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(SUMMARY_FIELDS)
        for o in self.outcomes:
            row = []
            for name in SUMMARY_FIELDS:
                value = getattr(o, name)
                if isinstance(value, list):
                    value = "; ".join(value)
                if isinstance(value, str) and value.startswith(_FORMULA):
                    value = "'" + value  # a spreadsheet shows it, never runs it (CSV injection)
                elif isinstance(value, float):
                    value = "" if not math.isfinite(value) else f"{value:.6g}"
                elif value is None:
                    value = ""
                row.append(value)
            writer.writerow(row)
        return buffer.getvalue()

    def to_junit(self) -> str:
        """JUnit XML: one test suite per spec (a bad or stopped spec: one errored case)."""
        suites = ET.Element("testsuites", name="edubal-verify", tests="0", failures="0",
                            errors="0")
        tests = failures = errors = 0
        for o in self.outcomes:
            if o.junit:
                suite = ET.fromstring(o.junit).find("testsuite")
                suite.set("name", f"edubal-verify.{o.key}")
                for case in suite.findall("testcase"):
                    case.set("classname", f"edubal.verify.{o.key}")
            else:
                suite = ET.Element("testsuite", name=_xml_text(f"edubal-verify.{o.key}"), tests="1",
                                   failures="0", errors="1", time=f"{o.seconds:.3f}")
                case = ET.SubElement(suite, "testcase", classname=_xml_text(f"edubal.verify.{o.key}"),
                                     name="the spec loads" if o.status == "bad input"
                                     else "the verification runs", time=f"{o.seconds:.3f}")
                error = ET.SubElement(case, "error", message=_xml_text(o.message),
                                      type=o.status)
                error.text = _xml_text(o.message)
            suites.append(suite)
            tests += int(suite.get("tests", "0"))
            failures += int(suite.get("failures", "0"))
            errors += int(suite.get("errors", "0"))
        suites.set("tests", str(tests))
        suites.set("failures", str(failures))
        suites.set("errors", str(errors))
        return ET.tostring(suites, encoding="unicode", xml_declaration=True)

    def _base_text(self) -> str:
        return (f"Judged with --base {self.base}: each spec gives its name and controller, the "
                "base everything else. " if self.base else "")

    def to_html(self, folder: Path | None = None) -> str:
        """The class summary page: counts, then a sortable table of the specs; its links
        to the reports relative to ``folder``, where the page is written (default: out)."""
        from .report import REPORT_CSS

        esc = html.escape
        counts = ", ".join(f"{n} {s}" for s, n in self.counts.items() if n)
        columns = (("spec", "key"), ("verdict", "status"), ("controller", "controller"),
                   ("why", "failing"), ("gain reduction [dB]", "gain_reduction_db"),
                   ("upper GM [dB]", "gain_margin_upper_db"), ("PM [deg]", "phase_margin_deg"),
                   ("delay [ms]", "delay_margin_s"), ("disk", "disk_margin"),
                   ("tilt [deg]", "certified_tilt_deg"),
                   ("tilt, sampled [deg]", "certified_tilt_sampled_deg"),
                   ("box: rho - 1", "box_spectral_radius_minus_1"),
                   ("P(stable)", "stability_probability"), ("time [s]", "seconds"))
        head = "".join(f"<th data-col='{i}' tabindex='0'>{esc(t)}</th>"
                       for i, (t, _) in enumerate(columns))
        rows = []
        for o in self.outcomes:
            cells = []
            for title, name in columns:
                value = getattr(o, name)
                sort = ""
                if name == "key":
                    link = Path(os.path.relpath(Path(os.path.abspath(self.out)) / o.report,
                                                os.path.abspath(folder or self.out))).as_posix()
                    if not link.startswith("../"):
                        link = "./" + link  # never read as a scheme (javascript:...)
                    text = (f"<a href='{esc(link)}'>{esc(o.key)}</a>" if o.report
                            else esc(o.key))
                    sort = o.key
                elif name == "status":
                    text, sort = esc(o.status.upper()), str(STATUSES.index(o.status))
                elif name == "failing":
                    shown = o.failing[:3] + ([f"and {len(o.failing) - 3} more"]
                                             if len(o.failing) > 3 else [])
                    text = esc("; ".join(shown) if o.failing else
                               ("" if o.status == "pass" else o.message))
                    if o.base_overrides:
                        text += esc((" (ignored, the base's: " if self.base else
                                     " (over the base's: ") + ", ".join(o.base_overrides) + ")")
                elif isinstance(value, float) or value is None:
                    if name == "delay_margin_s" and value is not None:
                        value = value * 1e3
                    margin = name in _MARGIN_FIELDS
                    if value is None:
                        text = ("unbounded" if margin and o.as_run_stable else "unstable"
                                if margin and o.as_run_stable is False else "-")
                        sort = ""
                    else:
                        text = (f"{value:.1f}" if name == "seconds" else f"{value:.4f}"
                                if name == "stability_probability" else f"{value:.3g}")
                        sort = repr(float(value))
                else:
                    text = esc(str(value))
                sort_attr = f" data-sort='{esc(sort)}'" if sort else ""
                cells.append(f"<td data-label='{esc(title)}'{sort_attr}>{text}</td>")
            rows.append(f"<tr class='{o.status.replace(' ', '-')}'>" + "".join(cells) + "</tr>")
        style = (REPORT_CSS + "body{max-width:none} tr.pass td:nth-child(2){color:#1a7f37;"
                 "font-weight:bold} tr.fail td:nth-child(2),tr.bad-input td:nth-child(2),"
                 "tr.error td:nth-child(2){color:#cf222e;font-weight:bold} th[data-col]{"
                 "cursor:pointer} th[aria-sort=ascending]::after{content:' \\25B2'}"
                 "th[aria-sort=descending]::after{content:' \\25BC'} #summary td,#summary th{"
                 "font-size:.85em} #summary td:nth-child(-n+4){overflow-wrap:anywhere}"
                 "@media (max-width:1100px){#summary tr:first-child{display:none}"
                 "#summary,#summary tbody,#summary tr,#summary td{display:block}"
                 "#summary td:empty{display:none} "
                 "#summary tr{border:1px solid #d0d7de;border-radius:4px;margin:0 0 .6em;"
                 "padding:.3em} #summary td{border:none;padding:1px 4px}"
                 "#summary td::before{content:attr(data-label) ': ';font-weight:bold;"
                 "color:#57606a}}")
        script = """
document.querySelectorAll('th[data-col]').forEach(th => {
  const sort = () => {
    const table = th.closest('table'), col = +th.dataset.col;
    const asc = th.getAttribute('aria-sort') !== 'ascending';
    table.querySelectorAll('th').forEach(h => h.removeAttribute('aria-sort'));
    th.setAttribute('aria-sort', asc ? 'ascending' : 'descending');
    const rows = Array.from(table.tBodies[0].rows).slice(1);
    const key = r => { const c = r.cells[col]; const s = c.dataset.sort;
      return s === undefined ? c.textContent : (isNaN(+s) ? s : +s); };
    rows.sort((a, b) => { const x = key(a), y = key(b);
      const missing = (x === '') - (y === '');
      if (missing) return missing;
      return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1); });
    rows.forEach(r => table.tBodies[0].appendChild(r));
  };
  th.addEventListener('click', sort);
  th.addEventListener('keydown', e => { if (e.key === 'Enter') sort(); });
});"""
        return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>EduBal verification: class summary ({len(self.outcomes)} specs)</title>
<style>{style}</style></head>
<body><h1>EduBal verification: class summary</h1>
<p class='lead'>{len(self.outcomes)} specs: {esc(counts)}. Exit code {self.exit_code}.
{esc(self._base_text())}Margins (GM gain, PM phase, delay, disk): the smallest over the as-run
model's loop-breaking points, the judged firmware on the station. Tilt: the certified region of
attraction (continuous, sampled-data). Box: the worst spectral radius minus 1 found over the
uncertainty box (below 0: stable). Click a column to sort.</p>
<table id='summary'><tr>{head}</tr>{''.join(rows)}</table>
<script>{script}</script></body></html>
"""


def run_batch(entries: Sequence[SpecEntry], out: Path, workers: int = 1,
              executor: Executor | None = None,
              firmware: str | None = None, base: str | Path | None = None,
              timeout: float = 3600.0) -> BatchResult:
    """Verify a batch's specs and write each one's reports to ``out/KEY/``; a progress bar
    over the specs on a terminal.

    Parameters
    ----------
    entries
        The specs (:func:`find_specs`).
    out
        The reports' folder.
    workers
        Specs at a time, each in a fresh process of its own.
    executor
        Instead of local processes, any ``concurrent.futures`` executor (a Dask client's).
    firmware
        The ``--firmware`` flag (over every spec's, the base's included).
    base
        The ``--base`` file, read once here: each spec gives only its name and controller.
    timeout
        Seconds a spec may take; past it, it is an ``error`` row (0 < timeout < 1e6).

    Returns
    -------
    BatchResult
        The outcomes in the order of the entries' keys.
    """
    from ..files import atomic_output
    from ..progress import enabled

    start = time.perf_counter()
    entries = list(entries)
    bar = None
    if enabled():
        from tqdm import tqdm

        bar = tqdm(total=len(entries), desc="verify", unit="spec")

    def done(outcome: SpecOutcome) -> None:
        folder = out / outcome.key
        try:
            for name, content in sorted(outcome.files.items()):
                if Path(name).name != name or name.startswith("."):
                    raise OSError(f"not a report file name: {name!r}")
                with atomic_output(folder / name, "wb") as f:
                    f.write(content)
        except (OSError, TypeError, ValueError) as err:  # a file where its folder would be
            outcome.status, outcome.junit, outcome.files = "error", "", {}
            outcome.message = (f"its reports could not be written to {folder} "
                               f"({getattr(err, 'strerror', None) or err}); rename the spec "
                               "or its folder")
        html_name = f"{outcome.name}.html"
        if html_name in outcome.files:
            outcome.report = (Path(outcome.key) / html_name).as_posix()
        outcome.files = {}
        if bar is not None:
            bar.set_postfix_str(f"{outcome.key}: {outcome.status}", refresh=False)
            bar.update(1)

    if not 0 < timeout < 1e6:
        raise ValueError(f"timeout: got {timeout}; use (0, 1e6) s")
    base_data = None
    if base is not None:
        from .spec import load_base

        base_data = load_base(base)  # read once, here: what every spec is judged by
    try:
        if executor is not None:
            outcomes = _dask_outcomes(entries, executor, firmware, base, base_data, timeout,
                                      done)
        else:
            outcomes = _process_outcomes(entries, max(1, workers), firmware, base, base_data,
                                         timeout, done)
    finally:
        if bar is not None:
            bar.close()
    return BatchResult([outcomes[e.key] for e in entries], time.perf_counter() - start,
                       0 if executor is not None else max(1, workers), Path(out),
                       str(base or ""))
