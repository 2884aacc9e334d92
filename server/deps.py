"""Dependencies shared by the routers: the console state, and the bearer-token check."""
from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, Header, Request

from .errors import ApiError


def console(request: Request):
    return request.app.state.console


def require_token(request: Request, authorization: Annotated[str | None, Header()] = None) -> None:
    """Every mutating call needs `Authorization: Bearer <token>` (printed by `serve` at start)."""
    token = request.app.state.console.token
    if not authorization or not authorization.startswith("Bearer "):
        raise ApiError(401, "unauthorized", "this call changes state: send 'Authorization: Bearer <token>' "
                                            "(the token `aermani-place serve` printed with the URL)",
                       headers={"WWW-Authenticate": "Bearer"})
    if not secrets.compare_digest(authorization[7:].strip().encode(), token.encode()):
        raise ApiError(401, "unauthorized", "the bearer token is wrong: use the one `aermani-place serve` printed",
                       headers={"WWW-Authenticate": "Bearer"})


Auth = [Depends(require_token)]
ConsoleDep = Annotated[object, Depends(console)]
