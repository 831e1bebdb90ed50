"""Rendering a dynamic scene: from the light fields, and the geometric ground truth.

`shading` hands a scene's lights to the spot cone and falloff of `lftools.shading`, where
the shading math that every renderer and the bake call is written once;
`reference` is the numpy light field renderer (the paper's Figure 6 as array code) and
`make_renderer`, which picks an engine by name through `lftools.registry`;
`numba_engine` renders the same pixels with numba; `truth` renders the posed meshes with
open3d ray casting; `result` is what every renderer returns; `frames` reads and writes
frames (EXR, PNG, contact sheets; `formats/frames.md`); `access` fills the numba engine's
arrays from a chunked compressed container, the chunks each frame reads (`ChunkCache`).
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["RenderOptions", "LightFieldRenderer", "make_renderer", "INTERPOLATORS", "view_order"], "reference"),
    "FastRenderer": "numba_engine",
    **dict.fromkeys(["TruthRenderer", "render_truth"], "truth"),
    "RenderResult": "result",
    **dict.fromkeys(["light_scale", "spot_factor", "falloff"], "shading"),
    **dict.fromkeys(["write_exr", "read_exr", "write_png", "read_png", "to_srgb8", "contact_sheet"], "frames"),
})
