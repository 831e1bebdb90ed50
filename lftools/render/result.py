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
    """(L, H, W) bool, one per `frame.lights`: the *shadow* of light l: the light is on and
    P is inside its cone (S_l > 0), yet no light of l arrives (P faces away, n·ω <= 0, or
    something blocks it: its own object or another). Both renderers can decide this without
    ambiguity. The stricter *cast* shadow (P faces the light, its own object does not hide
    it, another object does) is in ``extra["cast_shadow"]``: the light field renderer knows
    cos θ of P only where P is the first hit seen from the light, so attributing a dark
    point to "itself" or to "another object" can differ between the two renderers even when
    both agree that it is dark."""
    seconds: float = 0.0
    """Wall time of the render, seconds."""
    extra: dict = field(default_factory=dict)
    """Renderer-specific diagnostics (e.g. per-pixel depth)."""
