"""The OpenAPI 3.1 document, built from the endpoints components registered.

Because the document is generated from the same registry that adds the routes, every endpoint
the daemon serves is described here, and nothing is described that is not served.
"""
from __future__ import annotations

import re
from typing import TYPE_CHECKING

from c5xd import __version__

if TYPE_CHECKING:
    from c5xd.http.endpoints import Endpoint

_ERROR = {"type": "object", "required": ["error"], "properties": {"error": {
    "type": "object", "required": ["code", "message"],
    "properties": {"code": {"type": "string", "examples": ["not_found"]},
                   "message": {"type": "string"}}}}}

JOB_STATES = ["queued", "slicing", "ready", "printing", "paused", "done", "failed", "cancelled"]

_JOB = {"type": "object", "properties": {
    "id": {"type": "string"}, "name": {"type": "string"},
    "kind": {"type": "string", "enum": ["conformal", "gcode"]},
    "state": {"type": "string", "enum": JOB_STATES, "description":
              "queued: accepted, waiting for a slicing worker; slicing; ready: sliced (or plain "
              "G-code), waiting its turn in the queue; printing; paused; done; failed (reason "
              "says why, and for a print the last acknowledged line); cancelled"},
    "reason": {"type": ["string", "null"], "description": "why the job failed or was cancelled"},
    "settings": {"type": "object"},
    "report": {"type": ["object", "null"], "description": "quality report once sliced"},
    "calibration": {"type": ["object", "null"],
                    "description": "the calibration offsets the job was sliced with"},
    "queue_position": {"type": ["integer", "null"]},
    "progress": {"type": "object"},
    "files": {"type": "object", "additionalProperties": {"type": "string"}},
    "created": {"type": "number"}, "updated": {"type": "number"},
    "started": {"type": ["number", "null"]}, "finished": {"type": ["number", "null"]},
    "revision": {"type": "integer", "description": "bumped every time the settings change"}}}

_OBJ = {"type": "object"}
_OCTOPRINT_ERROR = {"type": "object", "required": ["error"],
                    "properties": {"error": {"type": "string"}}}
# Moonraker's: the HTTP status as the code
_MOONRAKER_ERROR = {"type": "object", "required": ["error"], "properties": {"error": {
    "type": "object", "required": ["code", "message"],
    "properties": {"code": {"type": "integer"}, "message": {"type": "string"}}}}}


def _settings_schema() -> dict:
    try:
        from slicing import SliceSettings
    except Exception:  # slicing not importable: describe the settings loosely
        return {"type": "object", "description": "the options of `c5x slice`"}
    schema = SliceSettings.model_json_schema()
    schema.pop("title", None)
    return schema


def schemas() -> dict:
    return {"Error": _ERROR, "Job": _JOB, "JobList": {"type": "object", "properties": {
        "jobs": {"type": "array", "items": {"$ref": "#/components/schemas/Job"}},
        "total": {"type": "integer", "description": "jobs matching, on every page"},
        "limit": {"type": "integer"}, "offset": {"type": "integer"}}},
            "Settings": _settings_schema(), "Object": _OBJ,
            "OctoPrintError": _OCTOPRINT_ERROR, "MoonrakerError": _MOONRAKER_ERROR}


def build(endpoints: list["Endpoint"]) -> dict:
    paths: dict[str, dict] = {}
    for ep in endpoints:
        op: dict = {"summary": ep.summary, "operationId": ep.operation_id, "tags": [ep.tag]}
        if ep.description:
            op["description"] = ep.description
        params = [{"name": name, "in": "path", "required": True,
                   "schema": ep.path_schemas.get(name, {"type": "string", "minLength": 1})}
                  for name in re.findall(r"{(\w+)}", ep.doc_path)]
        params += [query_param(name, spec) for name, spec in ep.params.items()]
        if params:
            op["parameters"] = params
        if ep.body:
            op["requestBody"] = {"required": True, "content": ep.body}
        op["responses"] = _responses(ep)
        if ep.schema == "Job" and ep.status == 201:
            op["responses"][str(ep.status)]["links"] = _job_links(endpoints)
        paths.setdefault(ep.doc_path, {})[ep.method.lower()] = op
    return {"openapi": "3.1.0",
            "info": {"title": "c5xd", "version": __version__,
                     "description": "Printer-side service for conformal layers on 5-axis "
                                    "(3+2, rotary-bed) printers."},
            "components": {"schemas": schemas(), "securitySchemes": {
                "apiKey": {"type": "apiKey", "in": "header", "name": "X-Api-Key"}}},
            "security": [{}, {"apiKey": []}],
            "paths": paths}


def _job_links(endpoints: list["Endpoint"]) -> dict:
    """From a created job to everything done with it (what stateful clients and tests follow)."""
    return {ep.operation_id: {"operationId": ep.operation_id,
                              "parameters": {"path.id": "$response.body#/id"}}
            for ep in endpoints if ep.doc_path.startswith("/api/jobs/{id}")
            # what every job has (a G-code job has no mesh, a queued one no G-code yet)
            and ep.doc_path.count("{") == 1 and not ep.doc_path.endswith("mesh.stl")}


def query_param(name: str, spec: str | dict) -> dict:
    """A query parameter: a plain description (a free string), or its schema with a
    ``description`` (and ``required``: true for one the endpoint cannot do without); an array schema is sent comma-separated (``?state=ready,done``)."""
    if isinstance(spec, str):
        return {"name": name, "in": "query", "required": False, "description": spec,
                "schema": {"type": "string"}}
    spec = dict(spec)
    out = {"name": name, "in": "query", "required": bool(spec.pop("required", False)),
           "description": spec.pop("description", "")}
    if spec.get("type") == "array":
        out.update(style="form", explode=False)
    out["schema"] = spec
    return out


def comma_list(values, description: str) -> dict:
    """A query parameter holding a comma-separated list of names from ``values``."""
    return {"type": "array", "items": {"type": "string", "enum": list(values)},
            "minItems": 1, "description": description}


def _responses(ep: "Endpoint") -> dict:
    ok = str(ep.status)
    if ep.response_type == "application/json":
        content = {"application/json": {"schema": {"$ref": f"#/components/schemas/{ep.schema}"}}}
    elif ep.response_schema is not None:
        content = {ep.response_type: {"schema": ep.response_schema}}
    else:
        content = {ep.response_type: {"schema": {"type": "string"}}}
    out = {ok: {"description": ep.summary, "content": content}}
    for other in ep.also:
        out[str(other)] = {"description": ep.summary, "content": content}
    if ep.status in (101, 204):  # a websocket upgrade, or an empty answer: no body
        out = {ok: {"description": ep.summary}}
    schema: dict = {"$ref": "#/components/schemas/Error"}
    if ep.tag in ("octoprint", "moonraker"):  # theirs; ours where no handler ran
        own = "OctoPrintError" if ep.tag == "octoprint" else "MoonrakerError"
        schema = {"anyOf": [{"$ref": f"#/components/schemas/{own}"}, schema]}
    err = {"content": {"application/json": {"schema": schema}}}
    out["4XX"] = {"description": "the request was wrong; the message says how", **err}
    out["5XX"] = {"description": "the daemon failed", **err}
    return out
