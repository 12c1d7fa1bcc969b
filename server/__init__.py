"""The therapy service: settings, models, migrations, REST API, audit and recorder.

The app factory is :func:`server.main.create_app`; the composition root that builds the
runtime and serves the app is ``server/compose.py``. The service talks to the controller
only through :class:`control.runtime.api.RuntimeFacade`.
"""

__all__: list[str] = []
