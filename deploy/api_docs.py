"""``docs/API.md``: every key of the bus, its message types and an example query, from ``proto/``.

    python -m deploy.api_docs > docs/API.md

tests/deploy/test_api_docs.py fails when the committed file differs from what this prints, so
a procedure or field added to ``proto/`` reaches the reference with the change that adds it.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
import types
import typing
from collections.abc import Iterator
from typing import Any, Final

import numpy as np
from pydantic import BaseModel
from pydantic.fields import FieldInfo

import proto
from deploy.contract import Declared, declared_procedures
from deploy.security import OPERATOR_PROCEDURES
from proto import keys
from proto.messages import (
    Empty,
    ErrorReply,
    JobQuery,
    JobResult,
    JobStatus,
    JobSubmitted,
    Message,
    Progress,
    ServiceInfo,
    VoxelGrid,
)
from proto.procedures import JobProcedure, info, job_result, job_status
from proto.stability import AnalyseRequest, BlockCells, StructureInput
from proto.voxeliser import VoxeliseRequest

SITE: Final[str] = "local"
"""The site the examples name (the default local site)."""


def _examples() -> dict[tuple[str, str], Message]:
    """Requests that run as they are against a local site."""
    pair = np.array([[0, 0, 0], [1, 0, 0]], dtype=np.int32)
    grid = VoxelGrid(origin_m=(0.0, 0.0, 0.0), pitch_m=0.075, shape=(2, 1, 1), cells=pair)
    found: dict[tuple[str, str], Message] = {
        ("voxeliser", "voxelise"): VoxeliseRequest(structure="simple-bench"),
        ("stability", "analyse"): AnalyseRequest(
            structure=StructureInput(blocks=[BlockCells(block_id="b0", cells=pair)])
        ),
    }
    planner = sys.modules.get("proto.planner")
    if planner is not None:
        found[("planner", "plan")] = planner.PlanRequest(target=grid, strategy="search")
        found[("planner", "pattern")] = planner.PatternRequest(target=grid)
    return found


_SCALARS: Final[dict[str, str]] = {
    "str": "string",
    "int": "integer",
    "float": "number",
    "bool": "boolean",
    "bytes": "bytes (base64 in JSON)",
}


def _type(annotation: Any) -> str:
    """A field's type as a reader of JSON sees it; message types link to their section."""
    if annotation is None or annotation is type(None):
        return "null"
    if "ndarray" in repr(annotation).lower():
        return "[Array](#arrays)"
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _type(args[0])
    if origin is typing.Literal:
        return " \\| ".join(json.dumps(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " \\| ".join(_type(a) for a in args)
    if origin in (list, tuple, set, frozenset):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(_type(a) for a in args) + "]"
        return f"list[{_type(args[0]) if args else 'any'}]"
    if origin is dict:
        return f"dict[{_type(args[0])}, {_type(args[1])}]" if args else "dict"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return f"[{annotation.__name__}](#{annotation.__name__.lower()})"
    if isinstance(annotation, type):
        return _SCALARS.get(annotation.__name__, annotation.__name__)
    return str(annotation).replace("typing.", "")


def _nested(annotation: Any) -> Iterator[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield annotation
    for arg in typing.get_args(annotation):
        yield from _nested(arg)


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    if info.default_factory is not None:
        return "default: empty" if info.default_factory in (list, dict) else "default: built"
    value = info.default
    if isinstance(value, BaseModel):
        return "default: built"
    return f"default: `{json.dumps(value, default=str)}`"


def _one_line(text: str | None) -> str:
    return " ".join((text or "").split())


def _model_section(model: type[BaseModel]) -> list[str]:
    lines = [f"### {model.__name__}", ""]
    doc = _one_line(model.__doc__) if model.__doc__ != BaseModel.__doc__ else ""
    if doc and model.__module__.startswith("proto"):
        lines += [doc, ""]
    fields = [(n, f) for n, f in model.model_fields.items() if n != "schema_version"]
    if not fields:
        return [*lines, "No fields: send `{}` (or nothing).", ""]
    lines += ["| field | type | | about |", "|---|---|---|---|"]
    for name, field in fields:
        about = _one_line(field.description)
        lines.append(f"| `{name}` | {_type(field.annotation)} | {_default(field)} | {about} |")
    return [*lines, ""]


def _models(procedures: list[Declared]) -> list[type[BaseModel]]:
    """Every message type the procedures reach, in order of first use."""
    order: dict[type[BaseModel], None] = {}
    todo: list[type[BaseModel]] = [ErrorReply, Progress, JobSubmitted, JobQuery, JobStatus,
                                   JobResult, ServiceInfo]  # fmt: skip
    for d in procedures:
        p = d.procedure
        todo += [p.request_type, p.result_type if isinstance(p, JobProcedure) else p.reply_type]
    todo += list(_event_messages().values())
    while todo:
        model = todo.pop(0)
        if model in order:
            continue
        order[model] = None
        for field in model.model_fields.values():
            todo += [m for m in _nested(field.annotation) if m not in order]
    return sorted(order, key=lambda m: m.__name__)


def _event_messages() -> dict[tuple[str, str], type[BaseModel]]:
    """(service, topic) -> its message, where the contract says which."""
    found: dict[tuple[str, str], type[BaseModel]] = {}
    twin = sys.modules.get("proto.twin")
    if twin is not None and hasattr(twin, "RobotEvent"):
        found[("twin", twin.ROBOT_TOPIC)] = twin.RobotEvent
    bridge = sys.modules.get("proto.bridge")
    if bridge is not None and hasattr(bridge, "BridgeEvent"):
        found[("bridge", bridge.EVENT_TOPIC)] = bridge.BridgeEvent
    return found


def _topics() -> list[tuple[str, str, str]]:
    """(service, topic, module) of every ``*_TOPIC`` constant of a proto module with a
    ``SERVICE``."""
    found: list[tuple[str, str, str]] = []
    for info_ in sorted(pkgutil.iter_modules(proto.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"proto.{info_.name}")
        service = getattr(module, "SERVICE", None)
        for constant, value in sorted(vars(module).items()):
            if constant.endswith("_TOPIC") and isinstance(value, str) and service:
                found.append((service, value, module.__name__))
    return found


def _example_json(d: Declared, examples: dict[tuple[str, str], Message]) -> str:
    p = d.procedure
    example = examples.get((p.service, p.name))
    if example is not None:
        return example.model_dump_json(exclude_defaults=True)
    if p.request_type is Empty:
        return "{}"
    required = {
        n: f"<{_type(f.annotation).split('](')[0].lstrip('[')}>"
        for n, f in p.request_type.model_fields.items()
        if f.is_required()
    }
    return json.dumps(required)


PREAMBLE: Final[str] = """# LatticeTwin on the bus: every key

Generated by `python -m deploy.api_docs > docs/API.md` from `proto/`; a test fails when it is
out of date. Every answer the `latticetwin` command gives, any other tool gets with a Zenoh
query to the same key (ARCHITECTURE.md). Examples name the site `{site}`.

## Keys

- `lt/{{site}}/@v1/{{service}}/rpc/{{procedure}}`: a procedure; `get` with the request as
  payload, one reply.
- `lt/{{site}}/@v1/{{service}}/evt/{{topic}}/{{id}}`: publications (robot states and
  commands); subscribe.
- `lt/{{site}}/@v1/@alive/{{service}}/{{instance}}`: the liveliness token of a running service;
  `liveliness().get` or a liveliness subscriber.
- `lt/{{site}}/@v1/jobs/{{job_id}}/progress`: a job's [Progress](#progress); subscribe.
- `lt/{{site}}/@v1/jobs/{{job_id}}/result`: a finished job's result; `get`.

`@v1` and `@alive` are verbatim chunks: `lt/{site}/**` matches neither, name them. Job ids
are `{{service}}-{{hash of the request}}`.

## Encodings

A query whose encoding is `application/json` is answered in JSON; anything else is read and
answered as msgpack (the default of our clients). A tool must therefore set the encoding:
command-line tools that send plain bytes are read as msgpack. Errors come back as a reply
error holding an [ErrorReply](#errorreply) in the query's format. A query for a service that
is not running ends at once with no reply.

### Arrays

A numpy array field crosses as `{{"dtype": "int32", "shape": [n, 3], "data": "<base64 of the
little-endian bytes>"}}` in JSON (raw bytes in msgpack).

## Asking from Python

```python
import json
import zenoh

KEY = "lt/{site}/@v1/voxeliser/rpc/voxelise"
CONFIG = {{
    "mode": "client",
    "connect": {{"endpoints": ["tcp/127.0.0.1:7447"]}},
    "scouting": {{"multicast": {{"enabled": False}}}},
    # a secured site: "tls/HOST:7447" above, and
    # "transport": {{"link": {{"tls": {{"root_ca_certificate": "certs/ca.pem"}}}},
    #               "auth": {{"usrpwd": {{"user": "viewer", "password": "..."}}}}}},
}}
REQUEST = json.dumps({{"structure": "simple-bench"}})
JSON = zenoh.Encoding("application/json")
with zenoh.open(zenoh.Config.from_json5(json.dumps(CONFIG))) as session:
    for reply in session.get(KEY, payload=REQUEST, encoding=JSON, timeout=30):
        if reply.ok is not None:
            print(json.loads(reply.ok.payload.to_bytes())["n_cells"])
        else:
            print("error:", json.loads(reply.err.payload.to_bytes()))
```

A job answers its submit at once with a [JobSubmitted](#jobsubmitted); subscribe to its
progress key, then `get` its result key (or call `job_result`) once
[JobStatus](#jobstatus)`.state` is `done`.

## Who may ask (secured sites)

A site beyond loopback authenticates every session (user = role): `viewer` queries read-only
procedures; `operator` also starts jobs (marked **job** below) and calls the procedures marked
**operator**; services serve; only `fleet` and `twin` may publish on
`lt/{{site}}/@v1/fleet/evt/robots/**` and `lt/{{site}}/@v1/twin/evt/robots/**` (robot commands).
See `deploy/security.py`.
"""


def _row(service: str, name: str, request: Any, reply: Any, note: str) -> str:
    key = keys.rpc(SITE, service, name)
    return f"| `{name}` | `{key}` | {_type(request)} | {_type(reply)} | {note} |"


def render() -> str:
    procedures = declared_procedures()
    examples = _examples()
    operator = set(OPERATOR_PROCEDURES)
    out = [PREAMBLE.format(site=SITE).rstrip("\n"), ""]
    order = [*keys.SERVICES, keys.SITE_SERVICE]
    services = sorted(
        {d.procedure.service for d in procedures},
        key=lambda s: (order.index(s) if s in order else len(order), s),
    )
    out += ["## Procedures", ""]
    for service in services:
        own = [d for d in procedures if d.procedure.service == service]
        has_jobs = any(d.is_job for d in own)
        out += [f"### `{service}`", ""]
        out += ["| procedure | key | request | reply | |", "|---|---|---|---|---|"]
        generic: list[Any] = [info(service)] if service != keys.SITE_SERVICE else []
        if has_jobs:
            generic += [job_status(service), job_result(service)]
        for d in own:
            p = d.procedure
            reply = p.result_type if isinstance(p, JobProcedure) else p.reply_type
            kind = "**job** (submit answers JobSubmitted)" if d.is_job else ""
            if (p.service, p.name) in operator:
                kind = "**operator**"
            out.append(_row(p.service, p.name, p.request_type, reply, kind))
        for p in generic:
            every = "every service" if p.name == "info" else "every job service"
            out.append(_row(p.service, p.name, p.request_type, p.reply_type, every))
        out.append("")
        if has_jobs:
            out += [f"Result key: `{keys.job_results(SITE, service).replace('$*', '{hash}')}`.", ""]
        out += ["Example payloads (JSON):", ""]
        for d in own:
            out.append(f"- `{d.procedure.name}`: `{_example_json(d, examples)}`")
        out.append("")
    out += ["## Events", "", "| key | message | declared in |", "|---|---|---|"]
    messages = _event_messages()
    for service, topic, module in _topics():
        key = keys.evt(SITE, service, topic) + "/{id}"
        model = messages.get((service, topic))
        out.append(f"| `{key}` | {_type(model) if model else 'see module'} | `{module}` |")
    out += [
        f"| `{keys.job(SITE, 'JOB_ID', 'progress').replace('JOB_ID', '{job_id}')}` | "
        "[Progress](#progress) | `proto.messages` |",
        "",
        f"Liveliness: `{keys.alive_all(SITE)}` lists every running service instance "
        f"(`{keys.alive(SITE, 'voxeliser', 'INSTANCE').replace('INSTANCE', '{instance}')}`).",
        "",
        "## Messages",
        "",
        "Every message also carries `schema_version` (integer, default `1`).",
        "",
    ]
    for model in _models(procedures):
        out += _model_section(model)
    return "\n".join(out).rstrip("\n") + "\n"


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
