"""Robustness over parameter boxes: certified bounds (:mod:`.certificate`) on interval
arithmetic (:mod:`.interval`)."""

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

__all__ = ["AffineFamily", "FormulaFamily", "BoxCertificate", "DestabilizingPoint", "ParametricFamily",
           "RobustStabilityMargin", "certify_box", "critical_mode", "destabilizing_point",
           "robust_stability_margin", "stability_measure"]
