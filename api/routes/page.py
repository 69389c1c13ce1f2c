"""The dispatch page: ``GET /`` and its assets under ``/assets/``, served from the package.

The page (``api/web/``: HTML, ES modules, CSS) talks only to this service; nothing is fetched
from elsewhere (no CDN, no map tiles), so it works on a site without internet. The
Content-Security-Policy header says so to the browser too. Assets are the files of
``api/web`` by name; anything else is 404.
"""

from __future__ import annotations

from importlib.resources import files

from fastapi import APIRouter
from fastapi.responses import Response

from ..core.errors import NotFound

__all__ = ["router", "ASSETS", "CONTENT_SECURITY_POLICY"]

router = APIRouter(include_in_schema=False)

_MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
}

#: Only this service: scripts, styles, images and requests.
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; "
    "frame-ancestors 'none'"
)


def _web():
    return files("api") / "web"


def _assets() -> dict[str, str]:
    """Asset name -> media type, of the files shipped in ``api/web``."""
    out = {}
    for entry in _web().iterdir():
        suffix = "." + entry.name.rsplit(".", 1)[-1] if "." in entry.name else ""
        if entry.is_file() and suffix in _MEDIA_TYPES:
            out[entry.name] = _MEDIA_TYPES[suffix]
    return out


#: The assets served under ``/assets/``: file name -> media type.
ASSETS = _assets()

_HEADERS = {
    "Cache-Control": "no-cache",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
}


@router.get("/")
def page() -> Response:
    """The dispatch page."""
    body = (_web() / "index.html").read_bytes()
    return Response(body, media_type=_MEDIA_TYPES[".html"], headers=_HEADERS)


@router.get("/assets/{name}")
def asset(name: str) -> Response:
    """A script, style sheet or image of the page, by file name."""
    media = ASSETS.get(name)
    if media is None:
        raise NotFound("asset", name, ("path", "name"))
    return Response((_web() / name).read_bytes(), media_type=media, headers=_HEADERS)
