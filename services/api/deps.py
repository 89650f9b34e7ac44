"""Request dependencies (context, bearer-token auth) and the upload-size middleware."""

from __future__ import annotations

import secrets
from typing import Any

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from services.api.context import ApiContext

bearer = HTTPBearer(auto_error=False, description="settings.api.token (env HUMANAV_API__TOKEN)")


def get_ctx(request: Request) -> ApiContext:
    return request.app.state.ctx  # type: ignore[no-any-return]


async def get_ctx_async(request: Request) -> ApiContext:
    """:func:`get_ctx` for ``async`` routes: FastAPI runs a sync dependency in the thread pool, this one not."""
    return request.app.state.ctx  # type: ignore[no-any-return]


def require_token(
    request: Request, cred: HTTPAuthorizationCredentials | None = Depends(bearer)
) -> None:
    """Mutating endpoints: ``Authorization: Bearer <settings.api.token>`` or 401."""
    token = get_ctx(request).settings.api.token
    if cred is None or cred.scheme.lower() != "bearer":
        raise HTTPException(401, "missing bearer token: send 'Authorization: Bearer <api token>'",
                            headers={"WWW-Authenticate": "Bearer"})
    if not secrets.compare_digest(cred.credentials.encode(), token.encode()):
        raise HTTPException(401, "wrong bearer token", headers={"WWW-Authenticate": "Bearer"})


class BodyTooLarge(Exception):
    pass


class UploadLimit:
    """ASGI middleware: request bodies over ``limit`` bytes get 413 (Content-Length checked up
    front; chunked bodies counted while they stream)."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limit
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    n = int(value)
                except ValueError:
                    n = -1
                if n > limit:
                    await self._reject(send, n)
                    return
        seen = 0
        exceeded = False
        replaced = False

        async def counted_receive() -> Any:
            nonlocal seen, exceeded
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > limit:
                    exceeded = True
                    raise BodyTooLarge()
            return msg

        async def guarded_send(msg: Any) -> None:
            # body parsers wrap our exception into their own error response: replace it by the 413
            nonlocal replaced
            if exceeded:
                if not replaced and msg["type"] == "http.response.start":
                    replaced = True
                    await self._reject(send, seen)
                return
            await send(msg)

        try:
            await self.app(scope, counted_receive, guarded_send)
        except BodyTooLarge:
            if not replaced:
                replaced = True
                await self._reject(send, seen)

    async def _reject(self, send: Any, n: int) -> None:
        import json

        body = json.dumps({"detail": f"request body of {n if n >= 0 else '?'} bytes exceeds the limit of "
                                     f"{self.limit} bytes (settings.api.max_upload_bytes)", "kind": "too_large"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})
