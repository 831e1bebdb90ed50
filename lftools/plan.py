"""Planning: what a scene needs from each model's light fields, measured from the scene.

`slab_usage` counts, over the animation, which slab each ray from the camera and from each
light to the model would use (the dominant axis of its direction in the model frame). A slab
that no ray uses need not be baked (DESIGN.md §2: fewer slabs are allowed where the scene
never looks from some side). Lights count as much as the camera: a shadow cast downwards
by an overhead light is read from the slab that faces up.
"""
from __future__ import annotations

import numpy as np

from .scene import Scene
from .slabs import SLAB_AXES

SAMPLES_PER_BOX = 125
"""Points per model box (5×5×5 grid) whose rays are counted."""


def _slab_names(dirs: np.ndarray) -> np.ndarray:
    """Dominant-axis slab name of each direction (travelling direction of the ray)."""
    a = np.argmax(np.abs(dirs), axis=1)
    sgn = np.sign(dirs[np.arange(len(dirs)), a])
    names = np.array(["+x", "+y", "+z", "-x", "-y", "-z"])
    # a ray travelling towards -x is seen from +x: slab '+x'
    return names[np.where(sgn < 0, a, a + 3)]


def box_points(bmin, bmax, n: int = 5) -> np.ndarray:
    g = [np.linspace(bmin[i], bmax[i], n) for i in range(3)]
    return np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)


def slab_usage(scene: Scene, bounds: dict) -> dict:
    """Per model: {'camera': {slab: count}, 'lights': {slab: count}} over all frames.

    bounds: model name → (bmin, bmax) in the model frame.
    """
    out = {m: {"camera": {s: 0 for s in SLAB_AXES}, "lights": {s: 0 for s in SLAB_AXES}} for m in bounds}
    for fr in scene.frames:
        for ob in fr.objects:
            if ob.model not in bounds:
                continue
            pts = box_points(*bounds[ob.model])
            sources = [("camera", fr.camera.position)] + [("lights", l.position) for l in fr.lights if l.on]
            for who, pos in sources:
                src = ob.pose.inverse_apply(np.asarray(pos, float)[None])[0]
                d = pts - src
                names, counts = np.unique(_slab_names(d), return_counts=True)
                for n, c in zip(names, counts):
                    out[ob.model][who][str(n)] += int(c)
    return out
