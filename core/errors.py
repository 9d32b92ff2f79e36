"""Errors the user sees as a message, never as a traceback."""


class InputError(ValueError):
    """Bad user input (a file, a scene, a parameter). The message names the problem."""


class SceneError(InputError):
    """The scene cannot be rendered as it is (no camera, no volume, ...)."""


class MethodRangeError(InputError):
    """A method was asked to run outside the regime it is valid in."""
