"""The shading model shared by the light field renderer and the ground truth (docs/design.md §4).

    I(P) = a ⊙ A(P) + Σ_l c_l ⊙ A(P) · max(0, n·ω_l) · V(P, l) · S_l(P) · F_l(P)

Only the light-dependent factors that do not come from the fields live here: the spot
factor S and the falloff F. Both renderers call these, so they cannot disagree.
"""
from __future__ import annotations

import numpy as np

from lftools.scene.model import Light


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / max(e1 - e0, 1e-12), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def spot_factor(light: Light, points: np.ndarray) -> np.ndarray:
    """S_l at world points (N, 3): 1 for a point light; for a spot, 1 inside the inner cone,
    a smoothstep in cos(angle) down to 0 at the outer cone."""
    if light.kind != "spot":
        return np.ones(len(points))
    w = points - light.position
    cosang = (w @ light.direction) / np.maximum(np.linalg.norm(w, axis=1), 1e-12)
    ci, co = np.cos(np.radians(light.inner_deg)), np.cos(np.radians(light.outer_deg))
    if ci <= co:  # inner == outer: a hard cone
        return (cosang >= co).astype(np.float64)
    return smoothstep(co, ci, cosang)


def falloff(light: Light, points: np.ndarray) -> np.ndarray:
    """F_l: 1 ('none', as in the paper) or 1/|L - P|^2 ('inverse-square')."""
    if light.falloff == "none":
        return np.ones(len(points))
    d2 = ((points - light.position) ** 2).sum(axis=1)
    return 1.0 / np.maximum(d2, 1e-12)


def light_scale(light: Light, points: np.ndarray) -> np.ndarray:
    """(N,) S_l · F_l, zero when the light is off."""
    if not light.on:
        return np.zeros(len(points))
    return spot_factor(light, points) * falloff(light, points)
