"""Errors of the tracker."""


class TrackingError(ValueError):
    """A video, a parameter or a scene that the tracker cannot work with; the message says why."""
