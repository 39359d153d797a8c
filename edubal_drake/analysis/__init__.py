"""The analysis library, one concept a module or folder.

``models/``
    The linear models of the loop: ``as_run`` (the lifted model of the firmware as it runs,
    the ideal model of the paper's plant with a linear law) and ``nonlinear`` (the paper's
    Eqs. 3-4 in closed form).
``margins``
    Gain, phase, delay and disk margins at any broken loop of either model.
``robust/``
    Robustness over parameter boxes: ``sampled`` (Monte Carlo, worst-case search, stability
    maps), ``scenario_monte_carlo`` (the full firmware loop over the box, process pool or
    Dask), ``certificate``, ``zero_exclusion``, ``families`` and ``interval`` (proved bounds).
``roa/``
    Regions of attraction: ``continuous`` (SOS), ``polytopic`` (the LMI verify runs),
    ``sampled`` (sampled-data), ``lmi`` (their shared machinery), ``falsification``.
``reproduce``, ``servo_response``, ``backlash``, ``isolation``
    The paper's numbers, the PI servo against the first-order one, describing-function
    limit cycles, a solver in a child process.

The paper's linear model and the designs the firmware needs are below this library
(:mod:`edubal_drake.linearize`, :mod:`edubal_drake.design`). The entry points are
re-exported here, each imported on first use.
"""

import importlib

#: Public name -> the module (relative to this package) that defines it.
_EXPORTS = {
    "as_run_model": "models.as_run", "ideal_model": "models.as_run", "AsRunModel": "models.as_run",
    "IdealModel": "models.as_run", "analyse_controller_margins": "margins",
    "analyse_model_margins": "margins", "broken_loop_margins": "margins",
    "multiloop_disk_margin": "margins", "LoopMargins": "margins", "MarginReport": "margins",
    "monte_carlo": "robust.sampled", "worst_case": "robust.sampled",
    "as_run_monte_carlo": "robust.sampled", "as_run_box_check": "robust.sampled",
    "scenario_monte_carlo": "robust.scenario_monte_carlo",
    "robust_stability_margin": "robust.certificate", "RobustStabilityMargin": "robust.certificate",
    "worst_case_disk_margin": "robust.worst_case", "WorstCaseDiskMargin": "robust.worst_case",
    "certify_roa": "roa.continuous", "certify_roa_box": "roa.polytopic",
    "certify_sampled_roa": "roa.sampled", "reproduce": "reproduce",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
