"""Exported slab folders: write → read gives the views back (both layouts), checksums catch a
changed file, stale files of an earlier export go, PFM is what an independent reader
(Pillow) reads, and parameters.cfg has every key the HCI benchmark's own reader takes.

The fields are baked here from a procedural sphere at a tiny resolution; no randomness.
"""
import configparser
import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp
from PIL import Image

from lftools.errors import ContainerError
from lftools.export.files import (LAYOUTS, decode_pfm, encode_pfm, read_manifest, read_slab_export, verify_slab_export,
                                  write_slab_export)
from lftools.export.views import hci_parameters, slab_views
from lftools.fields.bake import bake_model
from lftools.render.frames import to_srgb8
from lftools.scene.meshes import load_mesh
from lftools.scene.model import BakeSettings, Model, Texture

SOURCE = {"path": "x.h5", "name": "x.h5", "format": "lftools-fields", "version": 1, "tool": "t", "scene": "s", "sha256": "0"}


@pytest.fixture(scope="module")
def ball():
    m = Model("ball", procedural={"kind": "sphere", "radius": 0.5, "resolution": 40},
              texture=Texture(kind="checker", scale=0.2, colors=((0.9, 0.2, 0.1), (0.1, 0.3, 0.8))),
              bake=BakeSettings(slabs=("+x", "-y"), uv=(12, 10), st=(3, 4)))
    return bake_model(m, load_mesh(m))


def export(folder, mf, slab, layout, **kw):
    v = slab_views(mf.slabs[slab])
    params = hci_parameters(v, scene="s", model=mf.name, slab=slab)
    return v, write_slab_export(folder, v, layout=layout, parameters=params, source=SOURCE, model=mf.name, **kw)


def test_pfm_is_read_by_pillow_as_written_and_round_trips():
    a = np.arange(12, dtype=np.float32).reshape(3, 4) - 5.5
    a[1, 2] = np.nan
    data = encode_pfm(a)
    assert data.startswith(b"Pf\n4 3\n-1.0\n") and len(data) == len(b"Pf\n4 3\n-1.0\n") + 4 * 12
    import io

    got = np.asarray(Image.open(io.BytesIO(data)))  # Pillow's own PFM reader (row 0 at the top)
    np.testing.assert_array_equal(got, a)
    np.testing.assert_array_equal(decode_pfm(data), a)
    big = b"Pf\n4 3\n1.0\n" + np.ascontiguousarray(a[::-1]).astype(">f4").tobytes()  # big-endian, scale > 0
    np.testing.assert_array_equal(decode_pfm(big), a)


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(np.float32, hnp.array_shapes(min_dims=2, max_dims=2, max_side=9),
                  elements=st.floats(width=32, allow_nan=True, allow_infinity=True)))
def test_pfm_round_trips_any_float32_image(a):
    np.testing.assert_array_equal(decode_pfm(encode_pfm(a)), a)  # NaN where NaN, bit for bit elsewhere


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("slab", ["+x", "-y"])
def test_written_slab_reads_back_as_its_views(ball, tmp_path, layout, slab):
    v, manifest = export(tmp_path, ball, slab, layout)
    m, a = read_slab_export(tmp_path)
    assert m == json.loads((tmp_path / "manifest.json").read_text()) == manifest
    cov = v.coverage
    assert 0 < cov.mean() < 1  # the sphere leaves MISS around it
    np.testing.assert_array_equal(a["coverage"], cov)
    np.testing.assert_array_equal(a["png"][..., 3], np.where(cov, 255, 0))
    np.testing.assert_array_equal(a["png"][..., :3], np.where(cov[..., None], to_srgb8(v.rgb), 0))
    np.testing.assert_array_equal(a["exr_rgb"], v.rgb)
    np.testing.assert_array_equal(a["exr_alpha"], cov.astype(np.float32))
    for k in ("disparity", "depth"):
        np.testing.assert_array_equal(a[k], getattr(v, k))  # NaN where MISS, bit for bit elsewhere
        assert np.isnan(a[k][~cov]).all() and np.isfinite(a[k][cov]).all()
    assert verify_slab_export(tmp_path) == []


def test_a_changed_or_missing_file_fails_its_checksum(ball, tmp_path):
    export(tmp_path, ball, "+x", "hci")
    names = sorted(read_manifest(tmp_path)["files"])
    victim = tmp_path / names[3]
    data = bytearray(victim.read_bytes())
    data[-1] ^= 1
    victim.write_bytes(bytes(data))
    (tmp_path / names[5]).unlink()
    assert verify_slab_export(tmp_path) == sorted([names[3], names[5]])


def test_re_export_removes_the_files_it_no_longer_writes(ball, tmp_path):
    export(tmp_path, ball, "+x", "views", previews=True)
    assert (tmp_path / "preview_views.png").is_file() and (tmp_path / "preview_epi.png").is_file()
    export(tmp_path, ball, "+x", "views", previews=False)
    assert not (tmp_path / "preview_views.png").exists() and not (tmp_path / "preview_epi.png").exists()
    assert verify_slab_export(tmp_path) == []


def test_export_is_deterministic(ball, tmp_path):
    export(tmp_path / "a", ball, "-y", "hci")
    export(tmp_path / "b", ball, "-y", "hci")
    assert read_manifest(tmp_path / "a")["files"] == read_manifest(tmp_path / "b")["files"]


def test_manifest_of_another_format_or_version_is_refused(ball, tmp_path):
    export(tmp_path, ball, "+x", "views")
    doc = json.loads((tmp_path / "manifest.json").read_text())
    (tmp_path / "manifest.json").write_text(json.dumps({**doc, "version": 2}))
    with pytest.raises(ContainerError, match="version 2 is not supported"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({**doc, "format": "other"}))
    with pytest.raises(ContainerError, match="not an lftools-export manifest"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(ContainerError, match="no manifest"):
        read_manifest(tmp_path)


# Every key that the HCI benchmark's python-tools read (file_io.py, read_parameters), with the
# type it parses the value as.
HCI_KEYS = {
    "intrinsics": {"image_resolution_x_px": int, "image_resolution_y_px": int, "focal_length_mm": float,
                   "sensor_size_mm": float, "fstop": float},
    "extrinsics": {"num_cams_x": int, "num_cams_y": int, "baseline_mm": float, "focus_distance_m": float,
                   "center_cam_x_m": float, "center_cam_y_m": float, "center_cam_z_m": float,
                   "center_cam_rx_rad": float, "center_cam_ry_rad": float, "center_cam_rz_rad": float},
    "meta": {"disp_min": float, "disp_max": float, "frustum_disp_min": float, "frustum_disp_max": float,
             "depth_map_scale": float, "scene": str, "category": str, "date": str, "version": str,
             "authors": str, "contact": str},
}


def test_parameters_cfg_has_every_key_the_hci_reader_takes(ball, tmp_path):
    v, _ = export(tmp_path, ball, "-y", "hci")
    p = configparser.ConfigParser()
    p.read(tmp_path / "parameters.cfg")
    got = {s: {k: t(p.get(s, k)) for k, t in keys.items()} for s, keys in HCI_KEYS.items()}
    g = v.geometry
    assert (got["intrinsics"]["image_resolution_x_px"], got["intrinsics"]["image_resolution_y_px"]) == (g.width, g.height)
    assert (got["extrinsics"]["num_cams_x"], got["extrinsics"]["num_cams_y"]) == (g.cols, g.rows)
    lo, hi = v.disparity_range()
    assert got["meta"]["disp_min"] < lo < hi < got["meta"]["disp_max"]
    # The exact range lies inside the model box's (the frustum's): every hit is in the box.
    assert got["meta"]["frustum_disp_min"] <= lo and hi <= got["meta"]["frustum_disp_max"]


def test_hci_view_names_sort_into_the_camera_grid_as_the_hci_reader_assumes(ball, tmp_path):
    # HCI's read_lightfield: sorted input_*.png, view idx → (idx // num_cams_x, idx % num_cams_x).
    v, _ = export(tmp_path, ball, "+x", "hci")
    g = v.geometry
    names = sorted(p.name for p in tmp_path.glob("input_*.png"))
    assert len(names) == g.rows * g.cols
    assert len({v.coverage[r, c].tobytes() for r in range(g.rows) for c in range(g.cols)}) == len(names)  # all differ
    for idx, n in enumerate(names):
        img = np.asarray(Image.open(tmp_path / n))
        r, c = idx // g.cols, idx % g.cols
        np.testing.assert_array_equal(img[..., 3] > 0, v.coverage[r, c])


def test_frozen_version_1_export_still_opens_and_verifies():
    from pathlib import Path

    folder = Path(__file__).parent / "data" / "export_v1"  # a 2 × 3-view +z slab of a checkered ball
    assert verify_slab_export(folder) == []
    m, a = read_slab_export(folder)
    assert (m["version"], m["layout"], m["model"], m["slab"]["name"]) == (1, "hci", "ball", "+z")
    assert a["png"].shape == (3, 2, 5, 6, 4)  # rows = t (3), cols = s (2); H = Nv, W = Nu
    np.testing.assert_array_equal(a["png"][..., 3] > 0, a["coverage"])
    assert np.isfinite(a["disparity"][a["coverage"]]).all() and np.isnan(a["disparity"][~a["coverage"]]).all()
