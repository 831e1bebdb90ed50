"""Compression: block vectors, tree-structured VQ, entropy coding, and the paper's Table 1.

`blocks` cuts a slab's 5-channel rays into (bu, bv, bs, bt) block vectors and back
(coverage repaired so a MISS never moves); `vq` is the tree-structured vector quantizer
(scikit-learn estimator contract); `entropy` codes index streams with constriction;
`context` codes coverage and index streams conditioned on their neighbours (container
version 3); `container` compresses models, decodes them, and reads and writes the compressed container
(`formats/compressed.md`); `compress` resolves every model's codec from the scene file and
overrides and compresses all models in worker processes; `table` is the paper's Table 1
accounting; `access` opens a compressed container for random access (its chunks decoded on
demand, version 4).
"""
from lftools._exports import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["BlockSpec", "block_spec", "slab_to_blocks", "BLOCK_PRESETS"], "blocks"),
    "TreeVQ": "vq",
    **dict.fromkeys(["encode_indices", "decode_indices", "entropy_bits", "CODERS"], "entropy"),
    **dict.fromkeys(["Codec", "CompressedFields", "compress_model", "decode_model", "write_compressed",
                     "read_compressed", "decode_compressed"], "container"),
    **dict.fromkeys(["resolve_codecs", "scene_codec_settings", "compress_models"], "compress"),
    **dict.fromkeys(["container_table", "paper_table", "format_markdown", "format_csv"], "table"),
    "open_chunked": "access",
})
