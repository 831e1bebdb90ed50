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


def test_largest_frames_are_where_the_model_covers_most_pixels():
    from lftools.scene.selection import largest_frames

    px = {0: 10, 1: 50, 2: 50, 3: 0, 4: 40}
    assert largest_frames(px, 2) == [1, 2]
    assert largest_frames(px, 3) == [1, 2, 4]
    assert largest_frames(px, 9) == [0, 1, 2, 4]  # never a frame without the model
    assert largest_frames({0: 0, 1: 0}, 2) == []
