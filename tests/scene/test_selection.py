"""Frame selection (lftools.scene.selection) on a stand-in scene of five frames."""
from types import SimpleNamespace

import pytest

from lftools.errors import ConfigError
from lftools.scene.selection import frame_indices

SCENE = SimpleNamespace(frames=[object()] * 5)


def test_all_frames_by_default_and_the_given_ones_in_order():
    assert frame_indices(SCENE) == [0, 1, 2, 3, 4]
    assert frame_indices(SCENE, [3, 0, 3]) == [3, 0, 3]


@pytest.mark.parametrize("bad", [5, -1])
def test_a_frame_the_scene_lacks_is_a_config_error(bad):
    with pytest.raises(ConfigError, match=f"frame {bad} does not exist \\(the scene has 5 frames\\)"):
        frame_indices(SCENE, [0, bad])
