"""The HTTP adapter: a FastAPI app over the query API (``create_app``) and the ``serve`` command's server.

Layout: :mod:`.schemas` holds the pydantic request and response bodies, :mod:`.source` where the served
models come from (injected into the app), :mod:`.app` the routes, and ``static/`` the browser viewer.
"""

from __future__ import annotations

from costmap_learning.adapters.http.app import create_app
from costmap_learning.adapters.http.source import ModelSource

__all__ = ["ModelSource", "create_app"]
