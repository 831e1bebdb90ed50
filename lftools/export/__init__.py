"""Export: a slab's light field as sub-aperture views that other tools read (formats/export.md).

`views` turns a slab into a camera grid of pinhole views focused on its uv plane — colour,
coverage, depth and the disparity between neighbouring views, each array in image order —
and computes the HCI benchmark's parameters.cfg and the previews (compute only, no I/O);
`files` writes and reads an exported slab folder in the `hci` or `views` layout (PNG, EXR,
PFM, parameters.cfg, manifest.json with checksums; every write atomic). The light fields
come from `lftools.fields.load.load_light_fields` (a fields container, or a compressed one
decoded).
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["ViewGeometry", "SlabViews", "view_geometry", "slab_views", "ray_lengths", "hci_parameters",
                     "hci_disparity_bounds", "euler_xyz", "views_sheet", "epi_image"], "views"),
    **dict.fromkeys(["EXPORT_FORMAT", "EXPORT_VERSION", "LAYOUTS", "SLAB_DIRS", "view_names", "write_slab_export",
                     "read_slab_export", "read_manifest", "verify_slab_export", "encode_pfm", "decode_pfm",
                     "read_pfm", "write_pfm", "read_parameters", "encode_parameters"], "files"),
})
