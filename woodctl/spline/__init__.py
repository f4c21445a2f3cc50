"""Piecewise polynomials with exact peaks, and the paper's 3-5-3 spline (numpy only).

Two layers, one module each:

* the generic layer: :mod:`.poly` (real roots, exact extrema of batched
  polynomials on intervals) and :mod:`.piecewise` (:class:`PiecewisePolynomial`);
* the 3-5-3 construction: :mod:`.construct353` (coefficients, exact peaks and
  position extremes for candidate segment times) and :mod:`.peaks353`
  (:class:`Peaks353`, the swarm objectives' fast kernel).

Every name is re-exported here, so ``from woodctl.spline import ...`` keeps
working.  Derivations: ``docs/spline.md``.
"""

from __future__ import annotations

from .construct353 import check_four_points, coeffs_353, junction_states, peaks_353, quintic_normalized
from .peaks353 import Peaks353
from .piecewise import PiecewisePolynomial
from .poly import companion_roots, poly_abs_max, poly_min_max, polyder, polyval, real_roots_cubic

__all__ = [
    "PiecewisePolynomial",
    "poly_abs_max",
    "poly_min_max",
    "real_roots_cubic",
    "companion_roots",
    "polyval",
    "polyder",
    "coeffs_353",
    "peaks_353",
    "junction_states",
    "quintic_normalized",
    "check_four_points",
    "Peaks353",
]
