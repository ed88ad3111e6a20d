"""Health and login: the only API routes that do not need the token."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response, status
from pydantic import BaseModel, Field

from server import __version__
from server.deps import SettingsDep
from server.errors import WRITE, answers
from server.http.auth import COOKIE_NAME, auth_limiter, client_address, token_matches, too_many
from server.schemas.common import Body
from server.schemas.status import HealthOut

router = APIRouter(prefix="/api", tags=["access"])


class LoginBody(Body):
    """``POST /api/login``."""

    token: str = Field(min_length=1, max_length=4096)


class LoginOut(BaseModel):
    """Login answer."""

    ok: bool
    token_required: bool


@router.get("/health", response_model=HealthOut)
async def health(request: Request, settings: SettingsDep) -> dict[str, object]:
    """Liveness (never needs the token). ``token_required`` tells a page whether to ask, ``read_only``
    whether this server only shows the history.

    ``estop_port``: the port of the e-stop listener (``POST /api/estop`` there too);
    ``estop_listener``: how it is (``up``, ``restarting``, ``down``), how often it was
    found dead or hung and restarted, and why the last time;
    ``view_port``: the port the page embeds the 3D view from (null without the view).
    """
    listener = getattr(request.app.state, "estop_listener", None)
    view = getattr(request.app.state, "view_port", None)
    return {
        "ok": True,
        "version": __version__,
        "token_required": bool(settings.token),
        "read_only": settings.read_only,
        "estop_port": None if listener is None else listener.port,
        "estop_listener": None if listener is None else listener.health.as_dict(),
        "view_port": None if view is None else view.port,
    }


@router.post("/login", response_model=LoginOut, responses=answers(*WRITE, 401, 429))
async def login(body: LoginBody, request: Request, response: Response, settings: SettingsDep) -> LoginOut:
    """Check the token and set it as an HttpOnly cookie (for the page, its WebSockets, /viser/).

    429 with ``Retry-After`` after too many wrong tokens from the client's address (the
    right token is never refused).
    """
    if not settings.token:
        return LoginOut(ok=True, token_required=False)
    if not token_matches(settings.token, body.token):  # the right token is never refused
        limiter = auth_limiter(request)
        if limiter is not None:
            wait_s = limiter.retry_after_s(client_address(request))
            if wait_s:
                raise too_many(wait_s)
            limiter.failed(client_address(request))
        raise HTTPException(status_code=status.HTTP_401_UNAUTHORIZED, detail="wrong token")
    response.set_cookie(COOKIE_NAME, body.token, httponly=True, samesite="strict", path="/")
    return LoginOut(ok=True, token_required=True)


@router.post("/logout", response_model=LoginOut, responses=answers(*WRITE))
async def logout(response: Response, settings: SettingsDep) -> LoginOut:
    """Forget the login cookie."""
    response.delete_cookie(COOKIE_NAME, path="/", httponly=True, samesite="strict")
    return LoginOut(ok=True, token_required=bool(settings.token))
