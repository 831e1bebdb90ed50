"""What a renderer returns; the ground truth and the light field renderer both fill it, so
that verification compares like with like."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RenderResult:
    rgb: np.ndarray
    """(H, W, 3) float32 linear RGB; 0 where no object is hit."""
    object_id: np.ndarray
    """(H, W) int16: index into `frame.objects` of the object hit, -1 for background."""
    shadow: np.ndarray
    """(L, H, W) bool, one per `frame.lights`: the *cast shadow* of light l. The pixel's
    surface point would receive light l (light on, inside its cone, facing it: n·ω > 0, and
    not hidden from it by its own object) but another object blocks the light.

    Self-shadowed points are left out on purpose: the light field renderer knows cos θ of P
    only when P is the first hit seen from the light (the ratio field records first hits),
    so an attached shadow (P on the far side) and a self-cast shadow both look "occluded by
    itself" to it; both renderers therefore report the same, unambiguous set."""
    seconds: float = 0.0
    """Wall time of the render, seconds."""
    extra: dict = field(default_factory=dict)
    """Renderer-specific diagnostics (e.g. per-pixel depth)."""
