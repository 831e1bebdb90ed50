"""Which frames of a scene a stage works on."""
from __future__ import annotations

from lftools.errors import ConfigError


def frame_indices(scene, wanted=None) -> list[int]:
    """The frame indices `wanted` (in the order given), or every frame of `scene` when None;
    a ConfigError naming the first index the scene does not have."""
    n = len(scene.frames)
    if wanted is None:
        return list(range(n))
    bad = [i for i in wanted if not 0 <= i < n]
    if bad:
        raise ConfigError(f"frame {bad[0]} does not exist (the scene has {n} frames)")
    return list(wanted)


def largest_frames(pixels: dict, n: int) -> list[int]:
    """The `n` frames (sorted) in which a model covers the most pixels, ties to the earlier
    frame; frames where it covers none are never chosen, so the list may be shorter (empty
    for a model that no frame shows). pixels: frame index → the model's pixel count there."""
    seen = [(int(px), int(f)) for f, px in pixels.items() if px > 0]
    best = sorted(seen, key=lambda pf: (-pf[0], pf[1]))[:max(0, int(n))]
    return sorted(f for _, f in best)
