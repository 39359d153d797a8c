"""Robustness over parameter boxes: sampled (:mod:`.sampled`: Monte Carlo, worst-case search,
stability maps; :mod:`.scenario_monte_carlo`: the full firmware loop) and certified bounds
(:mod:`.certificate` with the Lyapunov test and :mod:`.zero_exclusion`, over the model
families of :mod:`.families`, on the interval arithmetic of :mod:`.interval`; worst-case disk
margins with bounds: :mod:`.worst_case`)."""

from .certificate import (
                          AffineFamily,
                          BoxCertificate,
                          DestabilizingPoint,
                          FormulaFamily,
                          ParametricFamily,
                          RobustStabilityMargin,
                          certify_box,
                          critical_mode,
                          destabilizing_point,
                          robust_stability_margin,
                          stability_measure,
)
from .worst_case import WorstCaseDiskMargin, worst_case_disk_margin
from .zero_exclusion import certify_box_zero_exclusion

__all__ = ["AffineFamily", "FormulaFamily", "BoxCertificate", "DestabilizingPoint", "ParametricFamily",
           "RobustStabilityMargin", "certify_box", "critical_mode", "destabilizing_point",
           "robust_stability_margin", "stability_measure", "certify_box_zero_exclusion",
           "WorstCaseDiskMargin", "worst_case_disk_margin"]
