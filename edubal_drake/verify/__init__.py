"""``edubal verify``: a controller and its requirements -> pass/fail checks and a report.

A SPEC (YAML) names the controller (any type of :mod:`edubal_drake.controllers`:
``lqr``/``lqr4``/``lqr3_siso``, ``state_feedback``, ``state_space``,
``transfer_function``, ``pid``, ``observer``, ``python``), the parameters and
their uncertainty, and the requirements::

    name: paper-lqr4
    controller: {type: lqr4, rate_hz: 200, delay_samples: 1}
    params: {robot: {l: 0.0857}}            # optional, same keys as a parameter file
    uncertainty:
      - {key: robot.l, low: 0.080, high: 0.095}
      - {key: servo.t_em, low: 0.08, high: 0.12}
    monte_carlo: {samples: 20000, seed: 0, as_run_samples: 200}   # ideal / as-run samples
    requirements:
      gain_margin_upper_db: 6        # a number: every loop-breaking point of the as-run model
      gain_margin_lower_db: 3        # tolerated gain reduction, dB (the plant is unstable)
      phase_margin_deg: {min: 30, at: [plant_input, "sensor:theta"], model: ideal}
      delay_margin_samples: 1        # extra delay tolerated, in controller samples
      disk_margin: 0.3
      multiloop_disk_margin: 0.1     # both models, all four controller inputs at once
      disk_skew: 0.0                 # 0 balanced, 1 sensitivity S, -1 complementary T
      stable_over_box: true          # worst-case search over the uncertainty box (ideal), and
      stable_over_box_model: both    # the firmware on sampled plants of the box (as_run): sampled
      robust_stability_margin: {min: 1, model: ideal, seconds: 30, max_boxes: 20000,
                                tolerance: 0.05}   # proved: the box scaled by min is stable
      worst_case_disk_margin: {min: 0.3, scale: 1, seconds: 30}  # proved over the box (ideal,
                                     # plant input): every robot's disk margin >= min
      min_stability_probability: 0.99
      min_certified_tilt_deg: 10     # region of attraction (continuous, sampled-data), simulated
      scenarios: [paper-fig7, my_scenario.yaml]   # built-in names or scenario files
      scenario_success_probability: {scenario: push, min: 0.99, samples: 400, seed: 0}
    roa: {saturation: true, samples: 100, rays: 8, seed: 0, volume_samples: 128,
          falsification_budget: 1500, falsification_trajectories: 20}

Margins are computed on two models (``analysis.margins``): ``ideal``, the
paper's linear model sampled at the controller rate with its compute delay,
and ``as_run``, the lifted linear model of the firmware as it runs on the
station (``analysis.models.as_run``: motors, sensors, estimators, 1 kHz PI loops,
the controller and its delay). A margin requirement is a number (it applies
to every loop-breaking point of the as-run model) or a mapping ``{min, at,
model}`` (``at``: a list of points, default all; ``model``: ``as_run``,
``ideal`` or ``both``); each point and model is one :class:`Requirement`
check. Points: ``plant_input``, ``controller_output`` and ``sensor:phi``,
``sensor:phi_dot``, ``sensor:theta``, ``sensor:theta_dot`` (the four signals
the controller reads). The robustness checks use the controller's linear law
and delay: on the ideal model a worst-case search, Monte Carlo and a map; on
the as-run model the firmware as built on sampled plants of the box (corners,
centre, random points) and ``as_run_samples`` Monte Carlo samples.
Every requirement becomes one :class:`Requirement` check; the report lists the
value, the limit and the verdict, in Markdown, HTML (with figures), JSON
and JUnit XML. Exit codes of the CLI: 0 all pass, 1 any fails, 2 bad input.

``scenarios`` and ``scenario_success_probability.scenario`` name built-in scenarios or
scenario files (``*.yaml``, relative to the spec's folder; :mod:`edubal_drake.scenarios`).
``scenario_success_probability`` runs the full nonlinear firmware loop of a
scenario on ``samples`` robots drawn from the uncertainty box (its physical
keys, robot.m/l/r/g; :mod:`~edubal_drake.analysis.robust.scenario_monte_carlo`),
the firmware built once for the nominal robot; it holds when the lower end of
the 95 % Wilson interval of the success rate reaches ``min`` (so 0.99 needs
about 400 clean runs). The runs go to a process pool, or to Dask with
``--dask``.

The region of attraction is certified twice. For the continuous-time nonlinear loop
(``analysis.roa.polytopic``: a delay-augmented gain replaced by its continuous equivalent; a
dynamic law on the augmented state by its continuous equivalent, the inverse of its
zero-order hold, its compute delay left out; a law without one is reported as not checked,
and fails). And for the sampled-data loop as the firmware
samples it (``analysis.roa.sampled``: its rate, its compute delay, the input held, the true
flow between samples, a dynamic law's discrete states and the delay line on the sampled
state; the PI loop as the first-order servo, the state measured exactly); a law without a
discrete linear model gets that row as not checked, and it fails. ``min_certified_tilt_deg`` holds
for each when the certified tilt from rest reaches the limit, the simulated samples of the
set converge (continuous) or decrease V over a period (sampled-data), and a falsification
search (optimizers over the set and over trajectories from its boundary,
:mod:`~edubal_drake.analysis.roa.falsification`) finds no counterexample; the report gives
the share of the simulated region of attraction in a box that the continuous certificate
covers (``volume_samples`` Sobol samples, 128 unless set; 0: not measured).

A spec may name a base file (``base: ../course.yaml``): a course's shared ``uncertainty``,
``requirements`` and the other keys but ``name`` and ``controller``, under the spec's own keys
(``load_spec(..., base=FILE)``, the ``--base`` flag: over them). Several specs or folders are a
batch (:mod:`.batch`): each verified as alone, on a process pool or Dask, with a class summary
(HTML, CSV, JSON) and one JUnit suite per spec (docs/course.md).

The package: :mod:`.spec` (schema, loading, base files, value checks), :mod:`.checks` (the
requirements evaluated), :mod:`.report` (the result and its Markdown, HTML, JSON, JUnit and
figures) and :mod:`.batch` (many specs, the class summary).
"""

from .batch import BatchResult, SpecOutcome, find_specs, run_batch
from .checks import run_verification
from .report import Requirement, VerificationResult
from .spec import (
    DEFAULT_SPEC,
    MARGIN_KEYS,
    MODELS,
    POINTS,
    MarginRequirement,
    Spec,
    load_base,
    load_spec,
    margin_requirements,
    spec_params,
    spec_uncertainty,
)

__all__ = ["Spec", "load_spec", "load_base", "spec_params", "spec_uncertainty", "run_verification",
           "find_specs", "run_batch", "BatchResult", "SpecOutcome",
           "VerificationResult", "Requirement", "DEFAULT_SPEC", "MARGIN_KEYS", "MODELS",
           "MarginRequirement", "margin_requirements", "POINTS"]
