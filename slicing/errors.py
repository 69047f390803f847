"""The one error type the slicing library raises for input a user can fix."""


class SliceInputError(ValueError):
    """Bad mesh, boundary or settings. The message is one line that says what and where."""
