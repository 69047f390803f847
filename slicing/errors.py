"""The one error type the slicing library raises for input a user can fix."""


class SliceInputError(ValueError):
    """Bad mesh, boundary or settings. The message is one line that says what and where."""


class RegistrationError(ValueError):
    """The probed part cannot be registered to the job's (too few touches, the wrong part, too
    far off). The message is one line that says why and at which probe point."""
