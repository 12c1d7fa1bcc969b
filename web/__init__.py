"""The clinician console (static pages served by the app) and the viser scene."""

__all__: list[str] = []
