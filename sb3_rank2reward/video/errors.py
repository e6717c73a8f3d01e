"""The error of a trajectory that cannot be used."""


class VideoError(ValueError):
    """A trajectory that cannot be used; the message names the file and the reason."""
