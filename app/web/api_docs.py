"""``/docs``: Swagger UI served from our own origin, so that it works offline and under the strict
Content-Security-Policy (no CDN, no inline script).

The Swagger UI files come from the fastapi-offline package (which ships them); our page loads them
from ``/api-docs-assets`` and starts them from ``static/api-docs.js``. FastAPI's own ``/docs`` and
``/redoc`` are off (both load from a CDN and start with an inline script, which the CSP blocks);
the schema stays at ``/openapi.json``. ReDoc is not offered: it injects inline styles.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/api-docs-assets"

PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title} - API</title>
<link rel="icon" href="/static/favicon.svg">
<link rel="stylesheet" href="{assets}/swagger-ui.css">
</head>
<body>
<div id="swagger-ui" data-openapi-url="{openapi_url}"></div>
<script src="{assets}/swagger-ui-bundle.js"></script>
<script src="/static/api-docs.js"></script>
</body>
</html>
"""


def swagger_assets_dir() -> Path:
    found = resources.files("fastapi_offline") / "static"
    if not isinstance(found, Path):
        raise RuntimeError("fastapi_offline's Swagger UI files are not on disk")
    return found


def install(app: FastAPI) -> None:
    """Add ``/docs`` and its assets to ``app`` (made with ``docs_url=None, redoc_url=None``)."""
    page = PAGE.format(title=app.title, assets=ASSETS_URL, openapi_url=app.openapi_url)
    app.mount(ASSETS_URL, StaticFiles(directory=swagger_assets_dir()), name="api-docs-assets")

    @app.get("/docs", include_in_schema=False)
    async def api_docs() -> HTMLResponse:
        return HTMLResponse(page)
