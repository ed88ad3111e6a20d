"""The page's static files and plotly.js: compressed, with validators, cacheable.

- The page (``web/``): Starlette's ``StaticFiles`` (ETag, Last-Modified, 304) behind
  gzip, with ``Cache-Control: no-cache`` (the browser keeps a copy and revalidates it,
  so a new version of the page shows at the next load).
- ``/vendor/plotly.min.js`` (4.8 MB, 1.4 MB gzipped): compressed once, on the first
  request, in a worker thread, and kept in memory; its ETag is the file's size and
  modification time; cached for a day.
"""

from __future__ import annotations

import asyncio
import gzip
import hashlib
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any

from fastapi.responses import FileResponse, Response
from starlette.middleware.gzip import GZipMiddleware
from starlette.requests import Request
from starlette.staticfiles import StaticFiles

Scope = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[MutableMapping[str, Any]]]
Send = Callable[[MutableMapping[str, Any]], Awaitable[None]]

PAGE_CACHE = "no-cache"
VENDOR_CACHE = "public, max-age=86400"


class _RevalidatedStatic:
    """ASGI app: the static files with ``Cache-Control`` added to their answers."""

    def __init__(self, directory: Path) -> None:
        self.files = StaticFiles(directory=directory, html=True)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        async def send_cached(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), (b"cache-control", PAGE_CACHE.encode())]
            await send(message)

        await self.files(scope, receive, send_cached)


def page_files(directory: Path) -> GZipMiddleware:
    """The ASGI app to mount at ``/``: the page's files, gzip-compressed when the client accepts it."""
    return GZipMiddleware(_RevalidatedStatic(directory), minimum_size=500)


class PrecompressedFile:
    """One large file served gzip-compressed from memory (compressed on first use).

    Args:
        path: The file.
        media_type: Its content type.
    """

    def __init__(self, path: Path, media_type: str) -> None:
        self.path = path
        self.media_type = media_type
        stat = path.stat()
        self.etag = '"' + hashlib.sha1(f"{stat.st_size}-{stat.st_mtime_ns}".encode()).hexdigest()[:20] + '"'
        self._gzipped: bytes | None = None
        self._lock = asyncio.Lock()

    async def gzipped(self) -> bytes:
        """The compressed bytes (compressed once, off the event loop)."""
        if self._gzipped is None:
            async with self._lock:
                if self._gzipped is None:
                    data = await asyncio.to_thread(self.path.read_bytes)
                    self._gzipped = await asyncio.to_thread(gzip.compress, data, 6, mtime=0)
        return self._gzipped

    async def response(self, request: Request) -> Response:
        """304 when the client has it, gzip when it accepts it, else the plain file."""
        headers = {"ETag": self.etag, "Cache-Control": VENDOR_CACHE, "Vary": "Accept-Encoding"}
        if self.etag in request.headers.get("if-none-match", ""):
            return Response(status_code=304, headers=headers)
        if "gzip" in request.headers.get("accept-encoding", ""):
            body = await self.gzipped()
            return Response(body, media_type=self.media_type, headers={**headers, "Content-Encoding": "gzip"})
        return FileResponse(self.path, media_type=self.media_type, headers=headers)
