"""The two documented error types of the project.

Every node and tool raises one of these for bad input, with a message that names the file, key,
field or parameter and what is wrong, so the user can fix it without reading code.
"""


class ConfigError(ValueError):
    """A parameter, system file or scenario file is invalid; start-up must stop."""


class LayoutError(ValueError):
    """A message does not match the expected record layout (missing/mistyped field, bad size)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field
