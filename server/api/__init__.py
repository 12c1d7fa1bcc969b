"""The REST API under ``/api/v1``: dependencies and routes by resource."""

__all__: list[str] = []
