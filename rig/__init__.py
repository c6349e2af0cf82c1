"""Rig control: instruments, safety, campaigns, recording, comparison, REST API, CLI."""


def software_version() -> str:
    """The installed capsule-rig version, or ``0+unknown`` when run from a plain checkout."""
    from importlib import metadata

    try:
        return metadata.version("capsule-rig")
    except metadata.PackageNotFoundError:
        return "0+unknown"
