"""A scene's `Light` in the shading model's terms (docs/design.md §4).

    I(P) = a ⊙ A(P) + Σ_l c_l ⊙ A(P) · max(0, n·ω_l) · V(P, l) · S_l(P) · F_l(P)

The formulas of the spot factor S and the falloff F are written once, in `lftools.shading`
(compiled numba scalar functions). This module only unpacks a `Light` for them: `light_terms`
for the numba engine's kernel, which calls `lftools.shading.light_factor` per pixel, and
`spot_factor`, `falloff`, `light_scale` over arrays of points for the numpy reference renderer
and the ground truth, which run the same compiled function over their points.
"""
from __future__ import annotations

import numpy as np

from lftools import shading
from lftools.scene.model import Light


def light_terms(light: Light) -> tuple[bool, float, float, bool]:
    """(spot, cos_inner, cos_outer, inverse_square): the light's arguments of
    `lftools.shading.light_factor` besides the point and the spot's axis."""
    cos_inner, cos_outer = shading.cone_cosines(float(light.inner_deg), float(light.outer_deg))
    return light.kind == "spot", cos_inner, cos_outer, light.falloff == "inverse-square"


def _factor(light: Light, points: np.ndarray, *, spot: bool, inverse_square: bool) -> np.ndarray:
    _, cos_inner, cos_outer, _ = light_terms(light)
    return shading.light_factor_array(np.ascontiguousarray(points, np.float64), np.asarray(light.position, np.float64),
                                      np.asarray(light.direction, np.float64), spot, cos_inner, cos_outer, inverse_square)


def spot_factor(light: Light, points: np.ndarray) -> np.ndarray:
    """(N,) S_l at world points (N, 3): 1 for a point light; for a spot, 1 inside the inner cone,
    a smoothstep in cos(angle) down to 0 at the outer cone (`lftools.shading.spot_factor`)."""
    spot, _, _, _ = light_terms(light)
    return _factor(light, points, spot=spot, inverse_square=False)


def falloff(light: Light, points: np.ndarray) -> np.ndarray:
    """(N,) F_l at world points (N, 3): 1 ('none', as in the paper) or 1/|L - P|^2
    ('inverse-square'; `lftools.shading.falloff`)."""
    _, _, _, inverse_square = light_terms(light)
    return _factor(light, points, spot=False, inverse_square=inverse_square)


def light_scale(light: Light, points: np.ndarray) -> np.ndarray:
    """(N,) S_l · F_l at world points (N, 3), zero when the light is off."""
    if not light.on:
        return np.zeros(len(points))
    spot, _, _, inverse_square = light_terms(light)
    return _factor(light, points, spot=spot, inverse_square=inverse_square)
