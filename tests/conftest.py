import os

os.environ.setdefault("LFTOOLS_QUIET", "1")

import numpy as np
import pytest


def bake_doc(doc):
    """Scene document → (scene, fields, meshes): every model baked, in memory."""
    from lftools.fields.bake import bake_model
    from lftools.fields.container import Fields
    from lftools.scene.meshes import load_mesh
    from lftools.scene.model import scene_from_dict

    scene = scene_from_dict(doc)
    meshes = {n: load_mesh(m) for n, m in scene.models.items()}
    fields = Fields({n: bake_model(m, meshes[n]) for n, m in scene.models.items()}, scene_name="test")
    return scene, fields, meshes


@pytest.fixture
def baked():
    return bake_doc
