"""What a bake will cost, from the scene file alone (no mesh read, nothing allocated): rays,
output bytes, scratch bytes and an estimated time, so that `lftools bake` can say it and
refuse an output that cannot fit before any work (docs/design.md §2)."""
from __future__ import annotations

import math
from dataclasses import dataclass

BAKE_RAYS_PER_SECOND = 5.5e6
"""Bake throughput the time estimate assumes: the benchmark scene's bake on this project's
2-core machine (75.2 M rays in 13.6 s, out/fields.config.json); a loaded machine is slower."""
CHUNK_INDEX_BYTES = 64
"""HDF5 bytes per stored chunk beyond its data (chunk index), a generous bound."""
CONTAINER_OVERHEAD_BYTES = 1 << 20
"""HDF5 bytes per container beyond its datasets (groups, attributes, user block), a bound."""


@dataclass(frozen=True)
class BakeEstimate:
    rays: int
    """Rays the bake casts (every slab of every model)."""
    output_bytes: int
    """Bytes of the fields container written."""
    scratch_bytes: int
    """Bytes of the largest slab's float32 depths, held in a scratch file beside the output
    until the slab's depth range is known."""
    seconds: float
    """Estimated time at BAKE_RAYS_PER_SECOND."""

    def line(self) -> str:
        """One line for the user: rays, output bytes, estimated time."""
        from lftools.atomic import bytes_words

        return (f"{self.rays:.4g} rays, {bytes_words(self.output_bytes)} output, "
                f"about {_duration(self.seconds)} at {BAKE_RAYS_PER_SECOND / 1e6:.1f} M rays/s")


def _duration(seconds: float) -> str:
    """'14 s', '6.0 min', '2.5 h', '8.1e+03 years'."""
    for unit, k in (("years", 3.15e7), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= 2 * k:
            return f"{seconds / k:.3g} {unit}"
    return f"{seconds:.0f} s"


def bake_estimate(models) -> BakeEstimate:
    """The estimate for baking `models` (lftools.scene.model.Model) as formats/fields.md stores them."""
    rays = out = scratch = 0
    for m in models:
        b = m.bake
        nu, nv = b.uv
        ns, nt = b.st
        per_slab = ns * nt * nu * nv
        boundary = 1 if b.boundary_bits > 0 else 0  # one uint8 code a ray (formats/fields.md, Boundary)
        per_ray = 3 + (1 if b.diffuse == "ratio" else 2) + (1 if b.depth_bits <= 8 else 2) + boundary
        rays += per_slab * len(b.slabs)
        out += len(b.slabs) * (per_slab * per_ray + (3 + boundary) * ns * nt * CHUNK_INDEX_BYTES)
        scratch = max(scratch, 4 * per_slab)
    return BakeEstimate(rays, out + CONTAINER_OVERHEAD_BYTES, scratch, rays / BAKE_RAYS_PER_SECOND)
