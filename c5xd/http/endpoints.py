"""One endpoint a part registers: its route and its documentation, which feeds /openapi.json."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Awaitable, Callable

from aiohttp import web

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


@dataclass
class Endpoint:
    method: str
    path: str
    handler: Handler
    summary: str
    tag: str = "server"
    description: str = ""
    body: dict | None = None          # OpenAPI requestBody.content
    params: dict[str, str | dict] = field(default_factory=dict)   # query: description or schema
    path_schemas: dict[str, dict] = field(default_factory=dict)
    response_schema: dict | None = None   # for a non-JSON response type
    status: int = 200
    also: tuple[int, ...] = ()        # other success statuses, with the same body
    schema: str = "Object"
    response_type: str = "application/json"

    @property
    def doc_path(self) -> str:
        """The path as documented: '{id:regex}' (the router's own match rule) is '{id}'."""
        return re.sub(r"{(\w+):[^}]*}", r"{\1}", self.path)

    @property
    def operation_id(self) -> str:
        words = [w.strip("{}") for w in self.doc_path.split("/") if w and w != "api"]
        return self.method.lower() + "_" + "_".join(words).replace(".", "_")
