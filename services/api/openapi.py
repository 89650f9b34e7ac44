"""The OpenAPI document says what the API does (checked by ``schemathesis run … --checks all``).

:func:`install` replaces the app's ``openapi()`` with one that completes FastAPI's document:

- every operation documents ``500`` (internal error, a :class:`Problem`); every operation with a request
  body documents ``400`` (a body that cannot be parsed: not UTF-8, not JSON) and ``413`` (over
  ``settings.api.max_upload_bytes``);
- multipart fields are what multipart can carry: an optional file is a ``binary`` string (never ``null``),
  an optional text field a string; a map upload's parts name the media types the importers read;
- links (:data:`LINKS`) say which response names which resource: a build's 202 is a *job* (its id goes
  to ``…/jobs/{job_id}``), the job's ``artefact_id`` the behavioural map, an upload's ``id`` the map.

:class:`AllowedMethods` (ASGI middleware) answers ``OPTIONS`` on any API path with ``204`` and an ``Allow``
header listing every method of that path, and puts the same complete list in the ``Allow`` header of a
``405`` (Starlette's lists only the methods of the first route that matched the path).
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

_METHODS = ("get", "put", "post", "delete", "patch", "head", "options", "trace")

PROBLEM = {"$ref": "#/components/schemas/Problem"}
MAP_MEDIA = "text/plain, application/geo+json, application/json, application/yaml, application/octet-stream"
IMAGE_MEDIA = "image/x-portable-graymap, application/octet-stream"


def _problem(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": PROBLEM}}}


def _not_null(prop: dict[str, Any]) -> dict[str, Any]:
    alts = prop.get("anyOf")
    if not alts:
        return prop
    rest = [a for a in alts if a.get("type") != "null"]
    if len(rest) != 1:
        return prop
    out = {k: v for k, v in prop.items() if k != "anyOf"}
    out.update(rest[0])
    return out


#: (method, path, status) of a response → its OpenAPI links: name → (method, path, parameters)
LINKS: dict[tuple[str, str, str], dict[str, tuple[str, str, dict[str, str]]]] = {
    ("post", "/maps", "201"): {
        "map": ("get", "/maps/{map_id}", {"map_id": "$response.body#/id"}),
        "geojson": ("get", "/maps/{map_id}/geojson", {"map_id": "$response.body#/id"}),
        "behavioural_maps": ("get", "/maps/{map_id}/behavioural-maps", {"map_id": "$response.body#/id"}),
    },
    ("post", "/maps/{map_id}/behavioural-maps", "202"): {  # a build job, not a behavioural map (yet)
        "job": ("get", "/maps/{map_id}/behavioural-maps/jobs/{job_id}",
                {"map_id": "$request.path.map_id", "job_id": "$response.body#/id"}),
        "cancel": ("delete", "/maps/{map_id}/behavioural-maps/jobs/{job_id}",
                   {"map_id": "$request.path.map_id", "job_id": "$response.body#/id"}),
    },
    ("get", "/maps/{map_id}/behavioural-maps/jobs/{job_id}", "200"): {  # once the job is done
        "artefact": ("get", "/maps/{map_id}/behavioural-maps/{bmap_id}",
                     {"map_id": "$request.path.map_id", "bmap_id": "$response.body#/artefact_id"}),
    },
    ("post", "/robots/{robot_id}/destination", "201"): {
        "mission": ("get", "/robots/{robot_id}/destination", {"robot_id": "$request.path.robot_id"}),
        "cancel": ("delete", "/robots/{robot_id}/destination", {"robot_id": "$request.path.robot_id"}),
    },
    ("post", "/robots/{robot_id}/pose", "200"): {
        "status": ("get", "/robots/{robot_id}/status", {"robot_id": "$request.path.robot_id"}),
    },
}  # fmt: skip


def _add_links(schema: dict[str, Any]) -> None:
    paths = schema.get("paths", {})
    for (method, path, status), links in LINKS.items():
        resp = paths.get(path, {}).get(method, {}).get("responses", {}).get(status)
        if resp is None:
            continue
        out = resp.setdefault("links", {})
        for name, (m, p, params) in links.items():
            op = paths.get(p, {}).get(m)
            if op is not None:
                out[name] = {"operationId": op["operationId"], "parameters": params}


def complete(schema: dict[str, Any]) -> dict[str, Any]:
    """The additions described in the module docstring, in place; returns ``schema``."""
    _add_links(schema)
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    comps.setdefault("Problem", {"title": "Problem", "type": "object", "required": ["detail"],
                                 "properties": {"detail": {"title": "Detail"},
                                                "kind": {"anyOf": [{"type": "string"}, {"type": "null"}], "title": "Kind"}}})
    for path_item in schema.get("paths", {}).values():
        for method, op in path_item.items():
            if method not in _METHODS:
                continue
            resp = op.setdefault("responses", {})
            resp.setdefault("500", _problem("internal error (a bug: the detail says where)"))
            body = op.get("requestBody")
            if body is None:
                continue
            resp.setdefault("400", _problem("the body cannot be parsed (not UTF-8, not JSON, a broken multipart body)"))
            resp.setdefault("413", _problem("the body exceeds settings.api.max_upload_bytes"))
            form = body.get("content", {}).get("multipart/form-data")
            if form is not None:
                ref = form.get("schema", {}).get("$ref", "")
                target = comps.get(ref.rsplit("/", 1)[-1]) if ref else form.get("schema")
                if target is not None:
                    props = target.get("properties", {})
                    for name in list(props):
                        props[name] = _not_null(props[name])
                    enc = form.setdefault("encoding", {})
                    if "file" in props:
                        enc.setdefault("file", {"contentType": MAP_MEDIA})
                    if "image" in props:
                        enc.setdefault("image", {"contentType": IMAGE_MEDIA})
    return schema


def install(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = complete(get_openapi(title=app.title, version=app.version, description=app.description,
                                                      routes=app.routes, openapi_version=app.openapi_version))  # fmt: skip
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


class AllowedMethods:
    """See the module docstring."""

    def __init__(self, app: Any, router_app: FastAPI) -> None:
        self.app = app
        self.router_app = router_app
        self._compiled: list[tuple[re.Pattern[str], set[str]]] | None = None

    def _table(self) -> list[tuple[re.Pattern[str], set[str]]]:
        if self._compiled is None:
            table = []
            for path, item in self.router_app.openapi().get("paths", {}).items():
                rx = re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(path)) + "$")
                table.append((rx, {m.upper() for m in item if m in _METHODS}))
            self._compiled = table
        return self._compiled

    def methods(self, scope: dict[str, Any]) -> set[str]:
        """The documented methods of the request's path (empty: not an API path)."""
        path = scope.get("path", "")
        out: set[str] = set()
        for rx, methods in self._table():
            if rx.match(path):
                out |= methods
        if "GET" in out:
            out.add("HEAD")
        return out

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        methods = None
        if scope["method"] == "OPTIONS":
            methods = self.methods(scope)
            if methods:
                allow = ", ".join(sorted(methods | {"OPTIONS"}))
                await send({"type": "http.response.start", "status": 204,
                            "headers": [(b"allow", allow.encode()), (b"content-length", b"0")]})  # fmt: skip
                await send({"type": "http.response.body", "body": b""})
                return

        async def guarded_send(msg: dict[str, Any]) -> None:
            nonlocal methods
            if msg["type"] == "http.response.start" and msg.get("status") == 405:
                methods = methods if methods is not None else self.methods(scope)
                if methods:
                    headers = [(k, v) for k, v in msg.get("headers", []) if k.lower() != b"allow"]
                    headers.append((b"allow", ", ".join(sorted(methods | {"OPTIONS"})).encode()))
                    msg = {**msg, "headers": headers}
            await send(msg)

        await self.app(scope, receive, guarded_send)
