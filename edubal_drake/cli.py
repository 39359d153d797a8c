"""Command-line interface: ``edubal COMMAND ...``.

Exit codes: 0 success, 1 a check failed (a reproduction row is a MISMATCH),
2 bad input (the message names the field and the fix; no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import contextmanager
from pathlib import Path

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class InputError(Exception):
    """Bad user input: reported as one line, exit code 2."""


def _load_params(path: str | None):
    """Load and validate parameters, including what only a design shows: the wheel-speed PI
    placement must exist for this motor and specification."""
    from .design import motor_pi_gains
    from .params import ParamsError, load_params

    try:
        params = load_params(path)
    except ParamsError as err:
        raise InputError(str(err)) from None
    try:
        motor_pi_gains(params)
    except ValueError as err:
        raise InputError(f"{path or 'parameters'}: {err}") from None
    return params


def _firmware(args: argparse.Namespace, params, controller=None) -> None:
    """Apply ``--firmware`` to ``params`` and check, before any work, that this firmware code
    can run ``controller`` (a configuration; None: nothing to check yet)."""
    from .firmware import check_firmware_code
    from .params import ParamsError

    code = getattr(args, "firmware", None)
    if code is None:
        return
    params.firmware.code = code
    if controller is None:
        return
    from .controllers import design_controller

    try:
        check_firmware_code(params, design_controller(controller, params), "--firmware")
    except (ParamsError, ValueError) as err:
        raise InputError(str(err)) from None


def _python_firmware_only(params, command: str) -> None:
    """The host's loop runs the Python firmware: the C firmware is the robot's (``edubal
    emulate --firmware c``, loop robot); any other ``firmware.code`` is refused in one line."""
    if params.firmware.code != "python":
        raise InputError(f"firmware.code: {command} runs the Python firmware on the host (the C "
                         "firmware runs on the robot: edubal emulate --firmware c); set "
                         "firmware.code: python")


def _write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (a temporary file beside it, renamed)."""
    from .files import atomic_output

    try:
        with atomic_output(path) as f:
            f.write(text)
    except OSError as err:
        raise InputError(f"{path}: cannot write ({err.strerror}); choose a writable --out") from None


def _cmd_paper(args: argparse.Namespace) -> int:
    from .analysis.reproduce import reproduce
    from .jsonout import strict_json

    params = _load_params(args.params)
    if args.out:
        for name in ("paper.json", "paper.md"):
            _writable("--out", Path(args.out) / name)
    result = reproduce(params)
    data = result.to_json()
    if args.out:
        out = Path(args.out)
        _write(out / "paper.json", json.dumps(strict_json(data), indent=2, allow_nan=False) + "\n")
        _write(out / "paper.md", _paper_markdown(result, args.params))
    if args.json:
        print(json.dumps(strict_json(data), indent=2, allow_nan=False))
    else:
        print(result.to_text())
        print()
        print("all rows agree with the paper" if result.ok
              else "some rows do not agree with the paper (MISMATCH/FAILS)")
    return EXIT_OK if result.ok else EXIT_FAILED


def _paper_markdown(result, params_path: str | None) -> str:
    from .shipped import docs_path

    src = params_path or "the paper's parameters (defaults)"
    return (
        "# EduBal: the paper reproduced by Drake\n\n"
        f"Parameters: {src}. Every computed value comes from the Drake model built from "
        "`urdf/edubal.urdf`; verdicts are explained in `docs/modeling.md` (installed: "
        f"`{docs_path('modeling.md')}`).\n\n"
        + result.to_markdown() + "\n"
    )


def _cmd_linearize(args: argparse.Namespace) -> int:
    import numpy as np

    from .jsonout import strict_json
    from .linearize import linearize_servo_plant

    model = linearize_servo_plant(_load_params(args.params))
    data = {"state": list(model.state), "outputs": list(model.outputs),
            "inputs": list(model.inputs), "A": model.A.tolist(), "B": model.B.tolist(),
            "C": model.C.tolist(), "D": model.D.tolist(),
            "theta_eq_deg": float(np.degrees(model.info["theta_eq"]))}
    if args.json:
        print(json.dumps(strict_json(data), indent=2, allow_nan=False))
        return EXIT_OK
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        print(f"state x = ({', '.join(model.state)}), input u = {model.inputs[0]}, "
              f"output y = ({', '.join(model.outputs)})")
        print(f"linearized at the upright equilibrium, body tilt {data['theta_eq_deg']:.4f} deg")
        for name in "ABCD":
            print(f"{name} =\n{getattr(model, name)}")
    return EXIT_OK


def _load_controller(path: str | None):
    from .controllers import load_controller
    from .params import ParamsError

    if path is None:
        return None
    try:
        return load_controller(path)
    except ParamsError as err:
        raise InputError(str(err)) from None


def _load_scenario(name: str, params=None):
    """The scenario of ``--scenario`` (a built-in name or a scenario file), checked against the
    robot ``params`` when given (its parameter changes, its sensor channels); InputError in one
    line otherwise."""
    from .params import ParamsError
    from .scenarios import get_scenario

    try:
        scenario = get_scenario(name)
        if params is not None:
            scenario.configured(params)
        return scenario
    except ParamsError as err:
        raise InputError(f"--scenario: {err}") from None


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .scenarios import is_scenario_file, run_scenario

    _in_range("--duration", args.duration, 0.0, 3600.0, "s", low_open=True)
    params = _load_params(args.params)
    scenario = _load_scenario(args.scenario, params)
    controller = _load_controller(args.controller)
    _firmware(args, params, controller or scenario.default_controller())
    inputs = (args.params, args.controller,
              args.scenario if is_scenario_file(args.scenario) else None)
    for flag, path, suffixes in (("--html", args.html, (".html", ".zip")),
                                 ("--csv", args.csv, (".csv",)),
                                 ("--png", args.png, (".png", ".svg", ".pdf")),
                                 ("--video", args.video, (".gif", ".mp4"))):
        if path:
            _writable(flag, Path(path), suffixes, inputs)
    duration = args.duration or scenario.duration
    # the work: ticks of the fastest clock over the run
    rate = max(params.firmware.pi_rate_hz, params.sensors.imu_rate_hz, 1000.0)
    if duration * rate > 2e7:
        raise InputError(f"--duration: {duration:g} s at {rate:g} Hz is {duration * rate:.3g} "
                         "ticks, more than 2e7 (about an hour at 1 kHz); shorten it")
    if args.video:
        from .viz.video import DEFAULT_SIGNALS, VideoError, check_video_request

        _in_range("--video-fps", args.video_fps, 1, 60)
        _in_range("--video-speed", args.video_speed, 0.05, 20.0)
        from .closed_loop import logged_signals

        logged = {name for names in logged_signals(params).values() for name in names}
        for name in args.video_signals or ():
            if name not in logged:
                raise InputError(f"--video-signals: {name!r} is not logged in this run")
        if duration < 0.05:
            raise InputError("--duration: a video needs a run of at least 0.05 s")
        try:
            check_video_request(args.video, args.video_signals or DEFAULT_SIGNALS, duration,
                                args.video_fps, args.video_speed)
        except VideoError as err:
            raise InputError(str(err)) from None
    meshcat = None
    if args.html:
        from .viz.recording import make_meshcat

        meshcat = make_meshcat()
    try:
        run = run_scenario(scenario, params, controller, args.duration, meshcat)
    except ValueError as err:
        raise InputError(str(err)) from None
    print(f"scenario {run.scenario.name}: {run.scenario.description}")
    for check in run.checks:
        print(f"  [{'pass' if check.passed else 'FAIL'}] {check.name}: {check.detail}")
    errors = run.estimator_errors()
    print(f"  estimator RMS error against truth ({run.params.firmware.estimator}): tilt "
          f"{errors['tilt_deg']:.3f} deg, tilt rate {errors['tilt_rate_deg_s']:.2f} deg/s, "
          f"wheel speed {errors['wheel_speed_rad_s']:.3f} rad/s")
    if args.html:
        from .viz.recording import save_html

        print(f"wrote {save_html(meshcat, args.html)}")
    if args.csv:
        run.result.write_csv(args.csv)
        print(f"wrote {args.csv}")
    if args.png:
        from .viz.plots import plot_run

        plot_run(run.result, run.params, f"{run.scenario.name}: {run.scenario.description}", args.png)
        print(f"wrote {args.png}")
    if args.video:
        from .viz.video import DEFAULT_SIGNALS, VideoError, render_video

        try:
            render_video(run.result, run.params, args.video,
                         args.video_signals or DEFAULT_SIGNALS, fps=args.video_fps,
                         speed=args.video_speed,
                         title=f"{run.scenario.name}: {run.scenario.description}")
        except VideoError as err:
            raise InputError(str(err)) from None
        print(f"wrote {args.video}")
    print("PASS" if run.passed else "FAIL")
    return EXIT_OK if run.passed else EXIT_FAILED


def _cmd_examples(args: argparse.Namespace) -> int:
    from .shipped import copy_examples, docs_path

    target = Path(args.dir)
    if target.exists() and not target.is_dir():
        raise InputError(f"DIR: {target} is not a folder; give a folder to copy the examples to")
    try:
        written = copy_examples(target)
    except FileExistsError as err:
        raise InputError(f"DIR: {err} exists; choose a new or empty folder (nothing is "
                         "overwritten)") from None
    except OSError as err:
        raise InputError(f"DIR: cannot write to {target} ({err.strerror or err})") from None
    folders = sorted({str(p.relative_to(target).parent) for p in written})
    print(f"wrote {len(written)} files to {target}: {', '.join(folders)}")
    print(f"  try: edubal verify {target / 'specs' / 'pid.yaml'} --out {target / 'out'}")
    print(f"       edubal simulate --scenario {target / 'scenarios' / 'drive_push.yaml'}")
    print(f"  documentation: {docs_path()} (guides: {docs_path('controllers.md')}, "
          f"{docs_path('scenarios.md')}, {docs_path('verification.md')})")
    return EXIT_OK


def _batch_mode(args: argparse.Namespace) -> bool:
    """Several specs, a folder or a summary asked for: the batch of :func:`_cmd_verify_batch`."""
    specs = args.spec or []
    return (len(specs) > 1 or args.summary is not None or args.workers is not None
            or any(Path(s).is_dir() for s in specs))


def _cmd_verify_batch(args: argparse.Namespace) -> int:
    """``edubal verify SPEC|DIR ...``: every spec verified, one report folder each, a class
    summary (HTML, CSV, JSON) and one JUnit file of a suite per spec."""
    import os

    from .params import ParamsError
    from .verify.batch import find_specs, run_batch

    if args.json:
        raise InputError("--json: with several specs the JSON is the summary's, "
                         "SUMMARY/summary.json (--summary DIR)")
    workers = args.workers if args.workers is not None else min(os.cpu_count() or 1, 2)
    if not 1 <= workers <= 256:
        raise InputError(f"--workers: got {workers}; use 1 .. 256 processes")
    if args.timeout is not None and not 1 <= args.timeout <= 86400:
        raise InputError(f"--timeout: got {args.timeout:g}; use 1 .. 86400 s")
    out = Path(args.out)
    summary = Path(args.summary) if args.summary is not None else out
    if args.base is not None:
        from .verify.spec import load_base

        try:
            load_base(args.base)
        except ParamsError as err:
            raise InputError(f"--base: {err}") from None
    try:
        entries = find_specs(args.spec, base=args.base)
    except ParamsError as err:
        raise InputError(str(err)) from None
    for flag, folder in (("--out", out), ("--summary", summary)):
        inside = [e for e in entries if Path(os.path.abspath(folder)) in
                  Path(os.path.abspath(e.path)).parents]
        if inside:
            raise InputError(f"{flag}: {folder} holds a spec of this batch ({inside[0].path}); "
                             "choose a folder outside the hand-ins")
    inputs = tuple(str(e.path) for e in entries) + ((args.base,) if args.base else ())
    for folder in (out, summary):
        if folder.exists() and not folder.is_dir():
            raise InputError(f"{'--out' if folder == out else '--summary'}: {folder} is a file; "
                             "give a folder")
    for name, suffix in (("summary.html", ".html"), ("summary.csv", ".csv"),
                         ("summary.json", ".json")):
        _writable("--summary", summary / name, (suffix,), inputs)
    junit = Path(args.junit) if args.junit else summary / "junit.xml"
    _writable("--junit", junit, (".xml",), inputs)
    import dataclasses

    reserved = [Path(os.path.abspath(summary / n))
                for n in ("summary.html", "summary.csv", "summary.json")]
    reserved.append(Path(os.path.abspath(junit)))
    for i, entry in enumerate(entries):  # a report folder where a summary file goes: that row
        folder = Path(os.path.abspath(out / entry.key))
        clash = next((r for r in reserved if r == folder or folder in r.parents
                      or r in folder.parents), None)
        if clash is not None and not entry.problem:
            entries[i] = dataclasses.replace(entry, problem=(
                f"its report folder {out / entry.key} would hold or be the summary's {clash.name}; "
                "rename the spec's folder"))
    _writable("--out", out / ".edubal-write-check", (), inputs)
    client = _dask_client(args.dask) if args.dask else None
    print(f"verify: {len(entries)} specs on "
          + (f"Dask ({args.dask})" if client else f"{workers} worker process"
             + ("es" if workers > 1 else "")), flush=True)
    try:
        result = run_batch(entries, out, workers=workers,
                           executor=client.get_executor() if client else None,
                           firmware=args.firmware, base=args.base,
                           timeout=args.timeout if args.timeout is not None else 3600.0)
    finally:
        if client is not None:
            client.close()
    width = max(len(o.key) for o in result.outcomes)
    for o in result.outcomes:
        print(f"  [{o.status.upper():>9}] {o.key:<{width}}  {o.message}")
    _write(summary / "summary.html", result.to_html(summary))
    _write(summary / "summary.csv", result.to_csv())
    _write(summary / "summary.json", json.dumps(result.to_json(), indent=2, allow_nan=False) + "\n")
    _write(junit, result.to_junit())
    counts = ", ".join(f"{n} {s}" for s, n in result.counts.items() if n)
    print(f"wrote {summary / 'summary.html'}, .csv, .json and {junit}; reports in {out}")
    print(f"{len(result.outcomes)} specs: {counts} (exit {result.exit_code})")
    return result.exit_code


def _cmd_verify(args: argparse.Namespace) -> int:
    from .params import ParamsError
    from .verify import load_spec, run_verification

    if _batch_mode(args):
        return _cmd_verify_batch(args)
    spec_path = args.spec[0] if args.spec else None
    if args.timeout is not None:
        raise InputError("--timeout: only with several specs (a batch)")
    try:
        spec = load_spec(spec_path, firmware=args.firmware, base=args.base)
    except ParamsError as err:
        raise InputError(str(err)) from None
    out = Path(args.out)
    inputs = (spec_path, args.base)
    for flag, path, suffix in (("--json", args.json, ".json"), ("--junit", args.junit, ".xml")):
        if path:
            _writable(flag, Path(path), (suffix,), inputs)
    for suffix in (".md", ".html", ".json", ".junit.xml"):  # the report files, by name
        _writable("--out", out / f"{spec.name}{suffix}", (), inputs)
    if args.dask:
        client = _dask_client(args.dask)
        try:
            result = run_verification(spec, out, executor=client.get_executor())
        finally:
            client.close()
    else:
        result = run_verification(spec, out)
    width = max(len(r.name) for r in result.requirements)
    print(f"verify {spec.name}:")
    for r in result.requirements:
        print(f"  [{'pass' if r.passed else 'FAIL'}] {r.name:<{width}}  {r.value}  (limit {r.limit})")
    stem = out / spec.name  # a name may hold dots: the suffixes are appended, never replaced
    _write(out / f"{spec.name}.md", result.to_markdown())
    _write(out / f"{spec.name}.html", result.to_html())
    _write(Path(args.json) if args.json else out / f"{spec.name}.json",
           json.dumps(result.to_json(), indent=2, allow_nan=False) + "\n")
    _write(Path(args.junit) if args.junit else out / f"{spec.name}.junit.xml", result.to_junit())
    if not result.passed:
        print("why it fails:")
        for sentence in result.failure_sentences():
            print(f"  - {sentence}")
    print(f"wrote {stem}.md, .html, .json and the JUnit XML")
    print("PASS" if result.passed else "FAIL")
    return EXIT_OK if result.passed else EXIT_FAILED


def _export_folder(out: Path, inputs: tuple) -> None:
    """``--out`` of ``edubal firmware``: a new or empty folder, or a previous export (its
    export.json there), never a file or a folder holding an input; checked writable."""
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} is a file; give a folder")
    for source in inputs:
        if source and out.resolve() in Path(source).resolve().parents:
            raise InputError(f"--out: {out} holds an input of this run ({source}); choose "
                             "another folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "export.json").is_file():
        raise InputError(f"--out: {out} is not empty and holds no export (export.json); "
                         "choose a new or empty folder")
    _writable("--out", out / "export.json", (".json",), inputs)


def _cmd_firmware(args: argparse.Namespace) -> int:
    from .firmware_export import check_export, export_firmware, load_export_source
    from .params import ParamsError
    from .systems.c_firmware import FirmwareBuildError

    out = Path(args.out)
    _export_folder(out, (args.source, args.params))
    if args.check:
        _load_scenario(args.scenario)
    try:
        source = load_export_source(args.source, args.params)
        exported = export_firmware(source, out)
    except (ParamsError, FirmwareBuildError) as err:
        raise InputError(str(err)) from None
    print(f"exported {exported.name} (hash {exported.spec_hash}) to {out}: edubal_config.c, "
          "edubal_config.h, Makefile, firmware/, export.json, README.md")
    if exported.linearized:
        print(f"  {exported.linearized}")
    verified = source.verified_firmware
    if source.kind == "controller":
        print("  not a spec: nothing about this controller was verified (edubal verify SPEC)")
    elif verified != "c":
        print(f"  note: the spec's verdicts are about the {verified or 'python'} firmware; "
              f"edubal verify {args.source} --firmware c judges this C code")
    if not args.check:
        print("  not built or checked (--no-check): make -C " + str(out))
        return EXIT_OK
    import shutil

    qemu = shutil.which("qemu-system-arm") is not None
    try:
        for line in check_export(exported, args.scenario, qemu=qemu):
            print(f"  {line}")
    except FirmwareBuildError as err:
        raise InputError(str(err)) from None
    except RuntimeError as err:
        print(f"edubal: export check failed: {err}", file=sys.stderr)
        return EXIT_FAILED
    if not qemu:
        print("  QEMU: not checked (qemu-system-arm missing; Debian: apt-get install "
              "qemu-system-arm)")
    return EXIT_OK


def _cmd_montecarlo(args: argparse.Namespace) -> int:

    from .analysis.robust.scenario_monte_carlo import process_pool, scenario_monte_carlo
    from .params import ParamsError
    from .verify import load_spec, spec_params, spec_uncertainty

    scenario = _load_scenario(args.scenario)
    if not 1 <= args.samples <= 100_000:
        raise InputError(f"--samples: got {args.samples}; use 1 .. 100000")
    _in_range("--seed", args.seed, 0, 2**63 - 1)
    _in_range("--duration", args.duration, 0.0, 600.0, "s", low_open=True)
    import os

    cores = os.cpu_count() or 1
    if args.workers is not None and not 1 <= args.workers <= 4 * cores:
        raise InputError(f"--workers: got {args.workers}; use 1 .. {4 * cores} (this machine "
                         f"has {cores} cores; --dask spreads beyond it)")
    if args.json:
        _writable("--json", Path(args.json), (".json",))
    try:
        spec = load_spec(args.spec, firmware=args.firmware)
        params, uncertain = spec_params(spec), spec_uncertainty(spec)
    except ParamsError as err:
        raise InputError(str(err)) from None
    _load_scenario(scenario, params)
    from .analysis.robust.scenario_monte_carlo import check_box_against_scenario

    try:
        check_box_against_scenario(scenario, uncertain)
    except ParamsError as err:
        raise InputError(f"--scenario: {err}") from None
    duration = args.duration or scenario.duration
    if args.samples * duration > 2e6:
        raise InputError(f"--samples, --duration: {args.samples} runs of {duration:g} s is "
                         f"{args.samples * duration:.3g} simulated seconds, more than 2e6 (a day "
                         "on 2 cores); fewer samples or shorter runs")
    run = dict(params=params, controller=spec.controller, scenario=scenario,
               uncertain=uncertain, n=args.samples, seed=args.seed, duration=args.duration)
    start = time.perf_counter()
    if args.dask:
        client = _dask_client(args.dask)
        try:
            result = scenario_monte_carlo(**run, executor=client.get_executor())
        finally:
            client.close()
    elif args.workers == 1:
        result = scenario_monte_carlo(**run)
    else:
        with process_pool(args.workers) as pool:
            result = scenario_monte_carlo(**run, executor=pool)
    seconds = time.perf_counter() - start
    lo, hi = result.interval()
    print(f"montecarlo {scenario.name}: {int(result.passed.sum())}/{result.n} runs passed, success "
          f"probability {result.success_probability:.4f} (95 % Wilson [{lo:.4f}, {hi:.4f}]) in "
          f"{seconds:.1f} s")
    for name, count in result.to_dict()["failed_checks"].items():
        print(f"  failed {count:5d}x: {name}")
    if result.ignored_keys:
        print(f"  not varied (not parameters of the full loop): {', '.join(result.ignored_keys)}")
    if args.json:
        data = {**result.to_dict(), "seconds": seconds,
                "values": {k: v.tolist() for k, v in result.values.items()},
                "passed": result.passed.tolist()}
        _write(Path(args.json), json.dumps(data, indent=2, allow_nan=False) + "\n")
    return EXIT_OK


def _dask_client(address: str):
    """A Dask client for ``address``; one clear line when Dask or the scheduler is missing."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--dask: Dask is not installed; pip install 'edubal-drake[dask]'") from None
    try:
        return Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        raise InputError(f"--dask: no Dask scheduler at {address} ({err.__class__.__name__}); "
                         "start one with 'dask scheduler' and 'dask worker'") from None


def _writable(flag: str, path: Path, suffixes: tuple[str, ...] = (),
              inputs: tuple = ()) -> None:
    """Fail early, before a long simulation, when an output file cannot be written: an existing
    regular file is opened for appending (its content untouched), a missing one is created
    exclusively and removed again; ``suffixes``: the file types the output can have;
    ``inputs``: files this run reads, which an output must never overwrite."""
    import os
    import stat

    if suffixes and path.suffix.lower() not in suffixes:
        raise InputError(f"{flag}: {path}: use a {' or '.join(suffixes)} file")
    for source in inputs:
        if source and Path(source).resolve() == path.resolve():
            raise InputError(f"{flag}: {path} is also an input of this run; choose another file")
    folder = path.parent if str(path.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        try:
            info = os.lstat(path)
        except FileNotFoundError:
            info = None
        if info is not None and not stat.S_ISREG(info.st_mode):
            what = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
            raise InputError(f"{flag}: {path} is {what}; give a file name")
        if info is None:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            os.close(fd)
            os.unlink(path)
        else:
            with open(path, "a"):
                pass
    except OSError as err:
        raise InputError(f"{flag}: cannot write {path} ({err.strerror}); choose another "
                         "path") from None


def _in_range(flag: str, value, low: float, high: float, unit: str = "",
              low_open: bool = False) -> None:
    """InputError unless ``low <= value <= high`` (``low < value`` with ``low_open``) and
    finite; None passes (an option not given)."""
    import math

    if value is None:
        return
    finite = isinstance(value, int) or math.isfinite(value)  # a huge int is finite, not a float
    ok = finite and (low < value if low_open else low <= value) and value <= high
    if not ok:
        show = str if isinstance(low, int) and isinstance(high, int) else (lambda v: f"{v:g}")
        interval = f"{'(' if low_open else '['}{show(low)}, {show(high)}]"
        shown = value if not isinstance(value, int) or abs(value) < 10**30 else \
            f"a {len(str(abs(value)))}-digit number"
        raise InputError(f"{flag}: got {shown}; use {interval}{' ' + unit if unit else ''}")


def _key(args) -> bytes | None:
    """The signing key: ``--key-file FILE`` (its bytes, trailing newline stripped), the
    ``EDUBAL_KEY`` environment variable, or ``--key TEXT`` (visible in the process list);
    None when none is given. Two sources at once, an empty key or one shorter than
    ``MIN_KEY_BYTES`` are errors (a key that silently turned signing off would leave the
    robot open; a short one falls to an offline search of one recorded HELLO). A key file
    that group or others can read is used with a warning."""
    import os
    import stat

    from .hardware.protocol import MIN_KEY_BYTES

    given = [name for name, value in (("--key", getattr(args, "key", None)),
                                      ("--key-file", getattr(args, "key_file", None)),
                                      ("EDUBAL_KEY", os.environ.get("EDUBAL_KEY")))
             if value is not None]
    if len(given) > 1:
        raise InputError(f"{', '.join(given)}: give the key one way (--key-file, EDUBAL_KEY or "
                         "--key), not several")
    make = "make one with: edubal key FILE"

    def checked(key: bytes, where: str) -> bytes:
        if not key:
            raise InputError(f"{where}: empty; an empty key would turn signing off ({make})")
        if len(key) < MIN_KEY_BYTES:
            raise InputError(f"{where}: {len(key)} bytes; a key needs at least {MIN_KEY_BYTES} "
                             f"({make})")
        return key

    if getattr(args, "key_file", None) is not None:
        try:
            key = Path(args.key_file).read_bytes().rstrip(b"\r\n")
            mode = os.stat(args.key_file).st_mode
        except OSError as err:
            raise InputError(f"--key-file: cannot read {args.key_file} ({err.strerror})") from None
        key = checked(key, f"--key-file {args.key_file}")
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            print(f"edubal: warning: --key-file {args.key_file} can be read by group or others; "
                  f"chmod 600 {args.key_file}", file=sys.stderr)
        return key
    if getattr(args, "key", None) is not None:
        return checked(args.key.encode(), "--key")
    env = os.environ.get("EDUBAL_KEY")
    if env is not None:
        if not env:
            raise InputError("EDUBAL_KEY: empty; unset it or give a key")
        return checked(env.encode(), "EDUBAL_KEY")
    return None


def _cmd_key(args: argparse.Namespace) -> int:
    """``edubal key FILE``: a new long-term key, 32 random bytes as 64 hex digits, in a file
    only its owner can read (mode 0600), never over an existing file."""
    import os
    import secrets

    path = Path(args.file)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise InputError(f"{path}: exists; a key file is never overwritten (choose another "
                         "name, or remove it first)") from None
    except OSError as err:
        raise InputError(f"{path}: cannot create it ({err.strerror})") from None
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32) + "\n")
    os.chmod(path, 0o600)
    print(f"wrote {path}: a 256-bit key (mode 0600); give it to the robot and its hosts with "
          f"--key-file {path}")
    return EXIT_OK


def _address(text: str, flag: str):
    from .hardware.transport import parse_address

    try:
        return parse_address(text, flag)
    except ValueError as err:
        raise InputError(str(err)) from None


def _open_transport(args, bind_default: str):
    """UDP (``--bind``, optional peer) or serial (``--serial``); InputError on failure."""
    from .hardware.transport import SerialTransport, TransportError, UdpTransport

    try:
        if getattr(args, "serial", None):
            return SerialTransport(args.serial, args.baud)
        peer = _address(args.robot, "--robot") if getattr(args, "robot", None) else None
        return UdpTransport(_address(args.bind or bind_default, "--bind"), peer)
    except TransportError as err:
        raise InputError(str(err)) from None


def _link_numbers(args) -> None:
    """The numbers both link verbs share, checked before any work."""
    _in_range("--duration", args.duration, 0.0, 7200.0, "s (the log is kept in memory)",
              low_open=True)
    _in_range("--robot-id", args.robot_id, 0, 0xFFFF)
    _in_range("--baud", args.baud, 300, 12_000_000, "baud")
    if args.csv:
        _writable("--csv", Path(args.csv), (".csv",))


def _cmd_emulate(args: argparse.Namespace) -> int:
    from .hardware.emulator import RobotConfig, run_emulator
    from .hardware.impairment import Impairments

    try:
        imp = Impairments(args.loss, args.delay, args.jitter, args.corrupt, args.duplicate,
                          args.reorder, args.impair_after).validate()
    except ValueError as err:
        raise InputError(str(err)) from None
    _in_range("--command-timeout", args.command_timeout, 5.0, 1000.0, "ms")
    _link_numbers(args)
    _in_range("--wait", args.wait, 0.0, 86400.0, "s", low_open=True)
    _in_range("--seed", args.seed, 0, 2**63 - 1)
    if args.spec:
        return _emulate_spec(args, imp)
    if args.exported:
        raise InputError("--exported: needs --spec, the spec or controller it was exported from")
    params = _load_params(args.params)
    if args.firmware is not None:
        if args.firmware != "python" and args.loop != "robot":
            raise InputError(f"--firmware {args.firmware}: the C firmware runs its loop on the "
                             "robot (--loop robot); --loop host runs the Python firmware on "
                             "the host")
        _firmware(args, params, _load_controller(args.controller) if args.controller else None)
    elif params.firmware.code != "python" and args.loop != "robot":
        raise InputError(f"firmware.code {params.firmware.code}: --loop host runs the Python "
                         "firmware on the host; set firmware.code: python or use --loop robot")
    if args.controller and args.loop != "robot":
        raise InputError("--controller: the robot runs no controller with --loop host (the host "
                         "does: edubal run --loop host --controller FILE)")
    controller = _load_controller(args.controller) if args.controller else None
    if controller is not None:
        from .controllers import design_controller

        try:
            design_controller(controller, params)
        except ValueError as err:
            raise InputError(f"--controller: {err}") from None
    key = _key(args)
    transport = _open_transport(args, "127.0.0.1:9750")
    config = RobotConfig(robot_id=args.robot_id, key=key, loop=args.loop,
                         command_timeout_ms=args.command_timeout,
                         voltage_limit=params.motor.voltage_limit, impairments=imp, seed=args.seed)
    import math

    with _terminate_like_interrupt():
        run_emulator(params, transport, config, duration=args.duration or math.inf,
                     wait_for_host=args.wait if args.wait is not None else math.inf,
                     csv_path=args.csv, controller=controller)
    return EXIT_OK


def _emulate_spec(args: argparse.Namespace, imp) -> int:
    """``edubal emulate --spec FILE [--exported DIR]``: the robot runs the C firmware of a spec's
    (or a controller file's) controller, as ``edubal firmware`` exports it, and reports its
    hash; with ``--exported`` the export's own host build runs."""
    import math

    from .firmware_export import expected_hash, linear_for_export, load_export_source
    from .hardware.emulator import RobotConfig, run_emulator
    from .params import ParamsError
    from .systems.c_firmware import FirmwareBuildError, FirmwareLibrary

    if args.controller:
        raise InputError("--controller: --spec names the controller already; give one of them")
    if args.loop != "robot":
        raise InputError("--spec: the exported controller runs on the robot (--loop robot)")
    if args.firmware not in (None, "c"):
        raise InputError(f"--firmware {args.firmware}: --spec runs the C firmware (float) as "
                         "exported; drop --firmware")
    library = None
    if args.exported:
        built = Path(args.exported) / "out" / "libedubal_fw_float.so"
        if not (Path(args.exported) / "export.json").is_file():
            raise InputError(f"--exported: {args.exported} is not an export folder (no "
                             "export.json): edubal firmware SPEC --out DIR writes one")
        if not built.is_file():
            raise InputError(f"--exported: {built} is missing; build it: make -C "
                             f"{args.exported} host")
    try:
        source = load_export_source(args.spec, args.params)
        source.params.firmware.code = "c"
        designed, _ = linear_for_export(source.designed, source.params)
        from .firmware import check_firmware_code

        check_firmware_code(source.params, designed, "--spec")
        spec_hash = expected_hash(source)
        if args.exported:
            library = FirmwareLibrary("float", built)
            if not library.exported:
                raise InputError(f"--exported: {built} is not an exported controller's build")
    except (ParamsError, FirmwareBuildError, ValueError) as err:
        raise InputError(f"--spec: {err}") from None
    params = source.params
    key = _key(args)
    transport = _open_transport(args, "127.0.0.1:9750")
    config = RobotConfig(robot_id=args.robot_id, key=key, loop="robot",
                         command_timeout_ms=args.command_timeout,
                         voltage_limit=params.motor.voltage_limit, impairments=imp, seed=args.seed)
    try:
        with _terminate_like_interrupt():
            run_emulator(params, transport, config, duration=args.duration or math.inf,
                         wait_for_host=args.wait if args.wait is not None else math.inf,
                         csv_path=args.csv, controller=designed, spec_hash=spec_hash,
                         exported=library)
    except ValueError as err:  # the exported build is not this controller's
        raise InputError(f"--exported: {err}") from None
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    import math

    from .hardware.interface import HardwareInterface, LinkConfig
    from .hardware.run import build_hardware_loop, run_hardware_loop, write_csv

    if bool(args.robot) == bool(args.serial):
        raise InputError("give exactly one of --robot HOST:PORT or --serial DEVICE")
    _link_numbers(args)
    _in_range("--watchdog-ms", args.watchdog_ms, 1.0, 10000.0, "ms")
    _in_range("--connect-timeout", args.connect_timeout, 0.0, 600.0, "s", low_open=True)
    params = _load_params(args.params)
    if args.loop == "host":  # the host runs the firmware
        _python_firmware_only(params, "edubal run --loop host")
    params.supervisor.start_armed = True
    from .controllers import Lqr

    robot_loop = args.loop == "robot"
    if robot_loop and args.controller:
        raise InputError("--controller: with --loop robot the controller runs on the robot "
                         "(edubal emulate --controller FILE); --loop host runs it here")
    if not robot_loop and args.set:
        raise InputError("--set: the firmware runs here with --loop host; its parameters are "
                         "in --params and --controller")
    writes = _parameter_writes(args.set or [])
    if args.spec and not robot_loop:
        raise InputError("--spec: the robot's controller is named with --loop robot (with --loop "
                         "host the controller runs here: --controller)")
    known = _known_hashes(args.spec or [])
    controller = _load_controller(args.controller) or Lqr(type="lqr4")
    if args.plot and not args.meshcat:
        raise InputError("--plot: needs --meshcat")
    if args.plot:
        from .hardware.controls import resolve_plots

        try:
            resolve_plots(args.plot)
        except ValueError as err:
            raise InputError(str(err)) from None
    if not robot_loop:  # the host's firmware: designed before the link opens
        from .controllers import design_controller

        try:
            design_controller(controller, params)
        except ValueError as err:
            raise InputError(f"--controller: {err}") from None
    key = _key(args)
    transport = _open_transport(args, "127.0.0.1:0")
    period = 0.005 if robot_loop else LinkConfig.period
    config = LinkConfig(robot_id=args.robot_id, key=key, period=period,
                        watchdog_periods=max(1, round(args.watchdog_ms * 1e-3 / period)))
    if robot_loop:
        from .hardware.remote_firmware import RemoteFirmware

        interface = RemoteFirmware(transport, config)
    else:
        interface = HardwareInterface(params, transport, config)
    controls = None
    if args.plot and not args.meshcat:
        raise InputError("--plot: needs --meshcat")
    if args.meshcat:
        from .hardware.controls import DEFAULT_PLOTS, MeshcatControls, resolve_plots

        try:
            plots = resolve_plots(args.plot or DEFAULT_PLOTS)
        except ValueError as err:
            raise InputError(str(err)) from None
        controls = MeshcatControls(params, plots=[p[0] for p in plots])
    source = controls.source if controls else None
    if robot_loop:
        from .hardware.run import build_remote_loop

        loop = build_remote_loop(interface, command_source=source)
    else:
        loop = build_hardware_loop(params, controller, interface, command_source=source)
    where = args.robot or args.serial
    what = "the robot's firmware (External mode)" if robot_loop else "firmware diagram here"
    print(f"edubal run: {what} against {where} (robot id {args.robot_id}); "
          "Ctrl-C stops (motors off)", flush=True)
    on_step = None
    if controls is not None:
        print(f"edubal run: Meshcat at {controls.meshcat.web_url()}", flush=True)
        on_step = controls.make_on_step(loop)
    from .hardware.host_link import RobotNotAnswering, WrongLoopMode

    def on_connect(loop):
        for spec, value in writes:
            reply = interface.link.request_parameter(spec.id, value)
            if reply is None:
                raise InputError(f"--set {spec.name}: the robot did not answer")
            if reply.result != 0:
                from .hardware.protocol import PARAM_RESULTS

                raise InputError(f"--set {spec.name}={value:g}: the robot refused it "
                                 f"({PARAM_RESULTS.get(reply.result, reply.result)}; range "
                                 f"{spec.low:g} .. {spec.high:g} {spec.unit}); it stays "
                                 f"{reply.value:g}")
            print(f"edubal run: {spec.name} = {reply.value:g} {spec.unit} (acknowledged)",
                  flush=True)
        if robot_loop:  # after this run's writes: what runs now
            print(f"edubal run: {_running_controller(interface.link, known)}", flush=True)

    try:
        with _terminate_like_interrupt():
            t, signals = run_hardware_loop(loop, args.duration or math.inf, on_step=on_step,
                                           connect_timeout=args.connect_timeout,
                                           on_connect=on_connect)
    except (RobotNotAnswering, WrongLoopMode) as err:
        raise InputError(f"{where}: {err}") from None
    stats = signals["link_stats"][-1] if len(t) else None
    if stats is not None:
        print("edubal run: link: telemetry {:.0f} accepted, {:.0f} dropped, loss {:.1%}, "
              "RTT median {:.2f} ms (p95 {:.2f}), jitter {:.3f} ms, {:.0f} Hz".format(*stats[:7]))
    if interface.timer.line():
        print(f"edubal run: host {interface.timer.line()} ({loop.scheduling})", flush=True)
    if robot_loop:
        print(f"edubal run: robot loop work max {interface.robot_work_max_us / 1e3:.3f} ms a "
              f"tick; link lost {interface.link_losses}x, sessions "
              f"{interface.link.endpoint.sessions_opened}", flush=True)
        watchdog = len(interface.robot_disarms)
        if watchdog:
            print(f"edubal run: the ROBOT disarmed itself ({watchdog}x; a restart?) and was not "
                  "re-armed from here: check it, then start again", flush=True)
    else:
        watchdog = interface.watchdog_trips
        if watchdog:
            print(f"edubal run: WATCHDOG tripped ({watchdog}x): motors were set to 0", flush=True)
    trips = _supervisor_trips(t, signals.get("status"))
    for line in trips:
        print(f"edubal run: SUPERVISOR {line}", flush=True)
    unconfirmed = interface.disarm_confirmed is False
    if unconfirmed:
        timeout = "its command timeout (parameter 1, 50 ms by default)"
        print("edubal run: the robot did NOT confirm the disarm (no telemetry acknowledged the "
              "ARM(0)): it may still be armed; " + (
                  f"with the firmware on board it keeps balancing, references at zero after "
                  f"{timeout}, until its supervisor or a hand switches it off" if robot_loop else
                  f"its motors stop after {timeout} without MOTOR_COMMANDs"), flush=True)
    if args.csv:
        write_csv(args.csv, t, signals)
        print(f"wrote {args.csv}")
    return EXIT_FAILED if watchdog or trips or unconfirmed else EXIT_OK


def _known_hashes(paths: list[str]) -> dict:
    """{hash: file} of the specs (or controller files) ``edubal run --spec`` names: what an
    export of each carries (``edubal firmware``)."""
    from .firmware_export import expected_hash, load_export_source
    from .params import ParamsError
    from .systems.c_firmware import FirmwareBuildError

    if len(paths) > 100:
        raise InputError("--spec: at most 100 files")
    known = {}
    for path in paths:
        try:
            known[expected_hash(load_export_source(path))] = path
        except (ParamsError, FirmwareBuildError, ValueError) as err:
            raise InputError(f"--spec {path}: {err}") from None
    return known


def _running_controller(link, known: dict) -> str:
    """What the robot says it runs (parameter ids 60-63: the exported controller's hash), named
    by the specs in ``known``."""
    words = []
    for i in range(4):
        reply = link.request_parameter(60 + i, None)
        if reply is None:
            return "WARNING: the robot did not answer which controller it runs"
        if reply.result != 0:
            return ("the robot's firmware reports no exported controller (the Python firmware, "
                    "or one without the hash ids)")
        words.append(int(reply.value))
    digest = "".join(f"{w & 0xFFFF:04x}" for w in words)
    if digest == "0" * 16:
        return "the robot runs a controller that was not exported (hash 0)"
    reply = link.request_parameter(64, None)  # firmware parameter writes since boot
    retuned = ("" if reply is None or reply.result != 0 or reply.value == 0 else
               f"; retuned since boot by {int(reply.value)} parameter writes: not the verified "
               "configuration")
    if digest in known:
        return f"the robot runs the controller of {known[digest]} (hash {digest}){retuned}"
    if known:
        return (f"WARNING: the robot runs a controller (hash {digest}) of none of the given "
                f"specs ({', '.join(known.values())}): not what was verified")
    return (f"the robot runs the exported controller with hash {digest} (--spec FILE names "
            f"it){retuned}")


def _parameter_writes(items: list[str]) -> list:
    """``NAME=VALUE`` strings as (ParamSpec, value), InputError naming the bad one."""
    import math

    from .hardware.robot_params import parameter, parameter_names

    out = []
    for item in items:
        name, sep, text = item.partition("=")
        try:
            spec = parameter(name.strip())
        except KeyError:
            raise InputError(f"--set {item}: unknown parameter {name!r}; one of "
                             f"{', '.join(parameter_names())}") from None
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not math.isfinite(value):
            raise InputError(f"--set {item}: expected NAME=NUMBER, e.g. pi.kp=0.5")
        if not spec.low <= value <= spec.high:
            raise InputError(f"--set {item}: {spec.name} must be in {spec.low:g} .. "
                             f"{spec.high:g} {spec.unit}")
        out.append((spec, value))
    return out


def _supervisor_trips(t, status) -> list[str]:
    """One line per fault the firmware's supervisor latched during the run (status log)."""
    import numpy as np

    from .ports import STATUS_NAMES

    if status is None or not len(t):
        return []
    what = {"fault_angle": "angle limiter tripped: the robot fell (or tilted past the limits)",
            "fault_slip": "slip monitor tripped: wheels slipping or the robot lifted",
            "fault_battery": "battery cut-off", "fault_sensor": "sensor fault (a non-finite input)"}
    lines = []
    for name, text in what.items():
        column = status[:, STATUS_NAMES.index(name)]
        if np.any(column > 0.5):
            lines.append(f"{text} at t = {t[int(np.argmax(column > 0.5))]:.2f} s")
    return lines


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (which flag, what is wrong), exit 2."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"edubal: error: {self.prog}: {message} (see {self.prog} "
                  "--help)\n")


def _firmware_flag(p) -> None:
    from .params import FIRMWARE_CODES

    p.add_argument("--firmware", choices=FIRMWARE_CODES, metavar="python|c|c-double",
                   help="the firmware code the loop runs: python (default), c (the C firmware in "
                        "float32, as a robot runs it), c-double (the same C source in double)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``edubal``."""
    from .shipped import docs_path

    parser = _Parser(
        prog="edubal", description="Model, analyse and verify the EduBal balancing robot in Drake.",
        epilog=f"Documentation (installed with the package): {docs_path()}. Examples to start "
               "from: edubal examples DIR.")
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

    from .scenarios import SCENARIOS

    p = sub.add_parser("simulate", help="simulate a scenario and judge it")
    p.add_argument("--scenario", required=True, metavar="NAME|FILE",
                   help=f"one of: {', '.join(SCENARIOS)}; or a scenario file (.yaml)")
    p.add_argument("--params", metavar="FILE", help="parameter YAML (default: the paper's values)")
    p.add_argument("--controller", metavar="FILE", help="controller YAML (default: the scenario's)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time [s]")
    p.add_argument("--html", metavar="FILE", help="write the Meshcat recording: FILE.html one "
                   "standalone page, FILE.zip page and assets apart (smaller; serve it)")
    p.add_argument("--csv", metavar="FILE", help="write every logged signal as CSV")
    p.add_argument("--png", metavar="FILE", help="write time-series plots (PNG or SVG by suffix)")
    p.add_argument("--video", metavar="FILE", help="write an animation of the robot beside its "
                   "signals (.gif; .mp4 with ffmpeg) for slides")
    p.add_argument("--video-signals", nargs="+", metavar="NAME",
                   help="1 to 4 logged signals beside the robot (default theta x voltage_left)")
    p.add_argument("--video-fps", type=int, default=25, metavar="N",
                   help="frames per second (default 25)")
    _firmware_flag(p)
    p.add_argument("--video-speed", type=float, default=1.0, metavar="X",
                   help="simulated seconds per video second (default 1)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("examples", help="copy the example specs, controllers and scenarios "
                       "to a folder, to start from")
    p.add_argument("dir", metavar="DIR", help="a new or empty folder (nothing is overwritten)")
    p.set_defaults(func=_cmd_examples)

    p = sub.add_parser("verify", help="check a controller against its requirements (CI); "
                       "several specs or folders: a batch with a class summary")
    p.add_argument("spec", nargs="*", metavar="SPEC",
                   help="spec YAML (default: the paper's LQR 4-state with standard requirements);"
                        " several, or folders (searched for specs): a batch")
    p.add_argument("--json", metavar="FILE", help="JSON result (default OUT/NAME.json)")
    p.add_argument("--junit", metavar="FILE", help="JUnit XML (default OUT/NAME.junit.xml; a "
                   "batch: SUMMARY/junit.xml, one test suite per spec)")
    p.add_argument("--out", default="out/verify", metavar="DIR",
                   help="report folder: NAME.md, NAME.html, figures (default out/verify; a "
                        "batch: OUT/KEY/ for each spec, KEY its path without .yaml)")
    p.add_argument("--base", metavar="FILE",
                   help="a base file (a course's requirements) that every spec is judged by: "
                        "a spec gives only its name and controller, the file everything else "
                        "(the spec's own base: is ignored)")
    p.add_argument("--summary", metavar="DIR",
                   help="a batch's class summary: summary.html, .csv, .json (default OUT)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="a batch: specs at a time, each in a process of its own (default: the "
                        "cores, at most 2)")
    p.add_argument("--timeout", type=float, metavar="S",
                   help="a batch: seconds a spec's process may take (its imports included), "
                        "past them it is stopped with all it started, an error row "
                        "(default 3600)")
    p.add_argument("--dask", metavar="SCHEDULER_ADDRESS",
                   help="a Dask cluster, e.g. tcp://host:8786: the Monte Carlo sweep (one spec) "
                        "or the specs (a batch)")
    _firmware_flag(p)
    p.set_defaults(func=_cmd_verify)

    p = sub.add_parser("firmware", help="export a controller as C for the robot: configuration, "
                       "sources and build, checked in the emulator's build and QEMU")
    p.add_argument("source", metavar="SPEC_OR_CONTROLLER",
                   help="a spec YAML (its robot and controller) or a controller YAML")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="export folder (new, empty, or a previous export)")
    p.add_argument("--params", metavar="FILE", help="robot parameters (controller files only)")
    p.add_argument("--scenario", default="push", metavar="NAME_OR_FILE",
                   help="the scenario the check replays (default push)")
    p.add_argument("--no-check", dest="check", action="store_false",
                   help="write the folder only: do not build it or check it")
    p.set_defaults(func=_cmd_firmware)

    p = sub.add_parser("montecarlo", help="a scenario of the full firmware loop on many robots "
                       "sampled from a spec's uncertainty box")
    p.add_argument("--scenario", required=True, metavar="NAME|FILE",
                   help=f"one of: {', '.join(SCENARIOS)}; or a scenario file (.yaml)")
    p.add_argument("--spec", metavar="SPEC", help="spec YAML for the controller, parameters and "
                   "uncertainty (default: the paper's LQR and its box)")
    p.add_argument("--samples", type=int, default=1000, metavar="N", help="runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated time of each run [s] (default: the scenario's)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per core)")
    p.add_argument("--dask", metavar="SCHEDULER_ADDRESS",
                   help="run on a Dask cluster instead, e.g. tcp://host:8786")
    _firmware_flag(p)
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.set_defaults(func=_cmd_montecarlo)

    def link_options(p):
        p.add_argument("--robot-id", type=int, default=1, metavar="N", help="robot id (default 1)")
        p.add_argument("--key", metavar="TEXT", help="per-robot signing key (frames must be "
                       "signed; shows in the process list: prefer --key-file or EDUBAL_KEY)")
        p.add_argument("--key-file", metavar="FILE", help="read the signing key from FILE")
        p.add_argument("--serial", metavar="DEVICE", help="use a serial line (COBS framing)")
        p.add_argument("--baud", type=int, default=921600, help="serial baud rate (default 921600)")
        p.add_argument("--params", metavar="FILE", help="parameter YAML (default: the paper's)")
        p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
        p.add_argument("--csv", metavar="FILE", help="write a CSV log at the end")

    def loop_option(p):
        p.add_argument("--loop", choices=("robot", "host"), default="robot",
                       help="where the firmware runs: on the robot (default; the host tunes and "
                       "watches it) or on the host (motor commands over the link)")

    p = sub.add_parser("key", help="write a new long-term key file (256 random bits, mode 0600)")
    p.add_argument("file", metavar="FILE", help="the key file to create (never overwritten)")
    p.set_defaults(func=_cmd_key)

    p = sub.add_parser("emulate", help="run the simulated robot in real time behind the protocol")
    p.add_argument("--bind", metavar="HOST:PORT", help="UDP address (default 127.0.0.1:9750; port 0"
                   " picks a free one)")
    for name, helptext in (("loss", "drop probability"), ("corrupt", "bit-flip probability"),
                           ("duplicate", "duplication probability"),
                           ("reorder", "reordering probability")):
        p.add_argument(f"--{name}", type=float, default=0.0, metavar="P", help=helptext)
    p.add_argument("--delay", type=float, default=0.0, metavar="MS", help="one-way delay [ms]")
    p.add_argument("--jitter", type=float, default=0.0, metavar="MS", help="extra uniform delay [ms]")
    p.add_argument("--impair-after", type=float, default=0.0, metavar="S",
                   help="start the impairments S s after the host connects (default 0)")
    p.add_argument("--command-timeout", type=float, default=50.0, metavar="MS",
                   help="robot-side command timeout: motors off (default 50 ms)")
    p.add_argument("--wait", type=float, metavar="S", help="give up if no host talks within S s")
    p.add_argument("--seed", type=int, default=0, help="seed of the impairments")
    p.add_argument("--controller", metavar="FILE",
                   help="the on-board firmware's controller YAML (--loop robot; default: the "
                   "paper's LQR)")
    loop_option(p)
    link_options(p)
    p.add_argument("--spec", metavar="FILE",
                   help="run this spec's (or controller file's) controller in the C firmware, as "
                        "edubal firmware exports it; the robot reports its hash")
    p.add_argument("--exported", metavar="DIR",
                   help="with --spec: run the export's own build (DIR/out, make -C DIR host)")
    _firmware_flag(p)
    p.set_defaults(func=_cmd_emulate)

    p = sub.add_parser("run", help="run the firmware diagram against a robot or the emulator")
    p.add_argument("--robot", metavar="HOST:PORT", help="the robot's UDP address")
    p.add_argument("--bind", metavar="HOST:PORT", help="local UDP address (default 127.0.0.1:0)")
    p.add_argument("--controller", metavar="FILE",
                   help="controller YAML for --loop host (default: paper LQR)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="write a robot parameter before arming (--loop robot; repeatable), e.g. "
                   "pi.kp=0.5 or controller.K[2]=-40; the robot checks the range and acknowledges")
    p.add_argument("--spec", action="append", metavar="FILE",
                   help="a verified spec (or controller file) the robot may run (repeatable): "
                        "run names the one whose exported hash the robot reports, or warns")
    loop_option(p)
    p.add_argument("--watchdog-ms", type=float, default=50.0, metavar="MS",
                   help="no telemetry for MS ms: motors to 0, fault (default 50)")
    p.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="give up when the robot sends no telemetry within S s (default 5)")
    p.add_argument("--meshcat", action="store_true",
                   help="Meshcat view with sliders (references, gains) and keys to drive")
    p.add_argument("--plot", nargs="+", metavar="SIGNAL",
                   help="live-plot these signals in Meshcat (e.g. theta_hat voltage_left rtt_median_ms)")
    link_options(p)
    p.set_defaults(func=_cmd_run)
    return parser


@contextmanager
def _terminate_like_interrupt():
    """While inside: SIGTERM (a service manager, ``kill``) handled like Ctrl-C, so a robot link
    stops the same way: motors off, files written, the summary printed. The previous handler
    comes back on exit."""
    import signal
    import threading

    def interrupt(_signum, _frame):
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


#: Linear algebra threads for the CLI and its child processes unless the environment says
#: otherwise: its matrices are small (4 to 40 states), so BLAS threads only contend with each
#: other and with the child processes (the default spec's verify: 25 s with OpenBLAS's
#: threads on 2 cores, 18 s without).
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _single_threaded_blas() -> None:
    """Before numpy loads (the CLI imports it lazily): the :data:`BLAS_THREADS` a variable
    the user did not set; children inherit them."""
    import os

    if "numpy" in sys.modules:
        return  # too late for this process (a caller that imported numpy first)
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``edubal`` console script; returns the exit code."""
    _single_threaded_blas()
    from . import progress

    args = build_parser().parse_args(argv)
    progress.enable()  # bars on a terminal's stderr only (EDUBAL_PROGRESS=0/1 overrides)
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
