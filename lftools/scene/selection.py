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
