"""A slab's rays written in the numba renderer's layout (lftools.render.numba_engine: `chan`
(R, 5) uint8 = R, G, B, then the diffuse codes, 1 ratio code and a 0 or 2 octahedral codes;
`depth` (R,) uint16 codes), for read_fields(packed=True) (lftools.fields.container.PackedRays).

The renderer packs the fields it is given with it too (numba_engine `_pack`; the fields
package does not import the renderer); tests/fields/test_packed.py checks the layout and
tests/render/test_packed_engine.py that a renderer on packed fields renders every pixel as one
that packs them itself.
"""
from __future__ import annotations

from numba import njit


@njit(cache=True)
def pack_rays(ambient, diffuse, depth_codes, chan, depth):
    """ambient (R, 3), diffuse (R, 1 or 2) uint8 and depth_codes (R,) unsigned integers of one
    slab into chan (R, 5) uint8 and depth (R,) uint16."""
    k = diffuse.shape[1]
    for r in range(ambient.shape[0]):
        chan[r, 0] = ambient[r, 0]
        chan[r, 1] = ambient[r, 1]
        chan[r, 2] = ambient[r, 2]
        chan[r, 3] = diffuse[r, 0]
        chan[r, 4] = diffuse[r, 1] if k > 1 else 0
        depth[r] = depth_codes[r]
