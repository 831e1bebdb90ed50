"""The errors a user can cause; the CLI prints them as one line and exits 2."""
from .fields import ContainerError
from .meshes import MeshError
from .scene import SceneError


class ConfigError(ValueError):
    """A stage's options are inconsistent."""


USER_ERRORS = (SceneError, ContainerError, MeshError, ConfigError, FileNotFoundError)
