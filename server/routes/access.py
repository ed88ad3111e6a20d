"""Health and login: the only API routes that do not need the token."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status
from pydantic import BaseModel, Field

from server import __version__
from server.auth import COOKIE_NAME, token_matches
from server.deps import SettingsDep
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
async def health(settings: SettingsDep) -> dict[str, object]:
    """Liveness (never needs the token). ``token_required`` tells a page whether to ask."""
    return {
        "ok": True,
        "version": __version__,
        "token_required": bool(settings.token),
        "read_only": settings.read_only,
    }


@router.post("/login", response_model=LoginOut)
async def login(body: LoginBody, response: Response, settings: SettingsDep) -> LoginOut:
    """Check the token and set it as an HttpOnly cookie (for the page, its WebSockets, /viser/)."""
    if not settings.token:
        return LoginOut(ok=True, token_required=False)
    if not token_matches(settings.token, body.token):
        raise HTTPException(status_code=status.HTTP_401_UNAUTHORIZED, detail="wrong token")
    response.set_cookie(COOKIE_NAME, body.token, httponly=True, samesite="strict", path="/")
    return LoginOut(ok=True, token_required=True)


@router.post("/logout", response_model=LoginOut)
async def logout(response: Response, settings: SettingsDep) -> LoginOut:
    """Forget the login cookie."""
    response.delete_cookie(COOKIE_NAME, path="/", httponly=True, samesite="strict")
    return LoginOut(ok=True, token_required=bool(settings.token))
