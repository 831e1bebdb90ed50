"""The errors a user can cause; the CLI prints them as one line and exits 2.

A leaf module: every package raises these, none of them is imported here.
"""


class SceneError(ValueError):
    """A scene file (or document) is invalid: one line naming the file and the field."""


class MeshError(ValueError):
    """A mesh file cannot be used: one line naming the file and what is wrong."""


class ContainerError(ValueError):
    """A fields or compressed container cannot be read: one line naming the file."""


class OutputError(ValueError):
    """An output cannot be written (lftools.atomic): one line naming the path and why."""


class ConfigError(ValueError):
    """A stage's options are inconsistent."""


USER_ERRORS = (SceneError, ContainerError, MeshError, ConfigError, OutputError, FileNotFoundError)
