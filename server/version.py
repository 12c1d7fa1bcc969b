"""The software version stored with every session."""

from __future__ import annotations

from importlib import metadata

__all__ = ["software_version"]


def software_version() -> str:
    """The installed pneuwrex version (``0+unknown`` when not installed)."""
    try:
        return metadata.version("pneuwrex")
    except metadata.PackageNotFoundError:
        return "0+unknown"
