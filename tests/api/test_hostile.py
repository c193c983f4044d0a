"""Hostile values in every field of every operation of the OpenAPI document, on SQLite and on
PostgreSQL: no answer is a 5xx, no refusal stores anything, and no refusal echoes what JSON cannot
carry or names a server path.

schemathesis (``test_fuzz``) draws values the schema describes; these are the values a schema has
no words for: text the database cannot encode (lone surrogates, NUL) or a reader would misread
(bidi and format controls), numbers past the database's 64-bit integers, NaN and infinity literals
(Python's JSON reads them), booleans where numbers go and numbers where booleans go, deep nesting,
duplicate keys. Each field gets the fixed list of its type, and hypothesis draws more of each kind.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from typing import Any
from urllib.parse import quote

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import select

from server.robot.kinematics import rest_posture
from storage.models import Base
from tests.api.conftest import make_client
from tests.api.factories import add_model, demo_body, prediction_body
from tests.live import free_port

# Hundreds to thousands of requests per database: make test-fast leaves it out.
pytestmark = pytest.mark.fuzz

SKIP = {("GET", "/api/jobs/{job_id}/events")}  # a stream that stays open while its job runs

# What JSON text can say that a JSON value cannot hold: written into the body as it is.
NAN, INFINITY, MINUS_INFINITY = "NaN", "Infinity", "-Infinity"


class Raw(str):
    """A literal JSON token, written into the body unquoted (NaN, 1e400, a deep nesting)."""


HOSTILE_CHARS = ["\ud800", "\udfff", "\x00", "\u202e", "\u2066", "\u200f", "\ufeff", "\u0007"]
HOSTILE_TEXT = ["a\ud800b", "nul\x00here", "\u202etxt.exe", "\u2066isolate\u2069", "\ufeffbom", "x" * 2**20]
HOSTILE_NUMBERS = [
    Raw(NAN),
    Raw(INFINITY),
    Raw(MINUS_INFINITY),
    Raw("1e400"),
    Raw("-0"),
    Raw("-0.0"),
    2**31,
    2**63 - 1,
    2**63,
    2**64,
    -(2**63) - 1,
    10**30,
    True,
    False,
    "1",
]
HOSTILE_BOOLEANS = [0, 1, "true", "", None]
DEEP = Raw("[" * 10_000 + "]" * 10_000)
HOSTILE_PATH = ["9223372036854775808", "18446744073709551616", "-1", "0", "1.5", "%00", "%ED%A0%80", "%E2%80%AE"]
HOSTILE_QUERY = [*HOSTILE_TEXT[:5], "9223372036854775808", "-9223372036854775809", "1e400", "NaN"]

hostile_text = st.text(st.sampled_from(["a", " ", *HOSTILE_CHARS]), min_size=1, max_size=6).filter(
    lambda s: any(c in s for c in HOSTILE_CHARS)
)
hostile_numbers = st.one_of(
    st.integers(min_value=2**63, max_value=2**200),
    st.integers(max_value=-(2**63) - 1, min_value=-(2**200)),
    st.sampled_from([Raw(NAN), Raw(INFINITY), Raw(MINUS_INFINITY), True, False]),
)


def to_json(value: Any) -> str:
    """JSON text of ``value``, with Raw tokens as they are and lone surrogates as escapes."""
    if isinstance(value, Raw):
        return str(value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)}: {to_json(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(to_json(v) for v in value) + "]"
    return json.dumps(value)  # ensure_ascii: a lone surrogate becomes "\ud800", legal JSON text


# Bodies the routes accept, so that a hostile field reaches the code past validation.
def valid_bodies(ids: dict[str, int]) -> dict[tuple[str, str], dict]:
    joints = rest_posture("left").tolist()
    return {
        ("POST", "/api/predict"): prediction_body(),
        ("POST", "/api/demos"): demo_body(task="reach", notes="n", tags=["t"]),
        ("PATCH", "/api/demos/{demo_id}"): {"status": "accepted", "task": "reach", "notes": "n", "tags": ["t"]},
        ("POST", "/api/demos/bulk"): {"ids": [ids["demo"]], "status": "accepted", "add_tags": ["a"]},
        ("POST", "/api/demos/bulk-delete"): {"ids": [ids["spare_demo"]]},
        ("POST", "/api/recordings"): {"arm": "left", "rate_hz": 50.0, "task": "reach"},
        ("POST", "/api/recordings/{recording_id}/samples"): {"seq": 0, "samples": [joints, joints]},
        ("POST", "/api/targets"): {"arm": "left", "joints": joints, "notes": "n"},
        ("PATCH", "/api/targets/{target_id}"): {"notes": "n"},
        ("PATCH", "/api/models/{model_id}"): {"status": "accepted", "decision_note": "looks right"},
        ("POST", "/api/templates"): {"demo_ids": [ids["demo"]]},
        ("POST", "/api/view/cube"): {"x": 0.2, "y": 0.0},
        ("PUT", "/api/link/teaching"): {"task": "reach", "notes": "n", "tags": ["t"]},
        ("POST", "/api/link"): {"url": "tcp://127.0.0.1:9", "insecure": False},
    }


def resolve(spec: dict, schema: dict) -> dict:
    while "$ref" in schema:
        schema = spec["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
    return schema


def plausible(spec: dict, schema: dict) -> Any:
    """A value of ``schema``'s type, from its default, enum or bounds where it has them."""
    schema = resolve(spec, schema)
    if "default" in schema and schema["default"] is not None:
        return schema["default"]
    for key in ("anyOf", "oneOf", "allOf"):
        options = [s for s in schema.get(key, []) if resolve(spec, s).get("type") != "null"]
        if options:
            return plausible(spec, options[0])
    if "enum" in schema:
        return schema["enum"][0]
    if "const" in schema:
        return schema["const"]
    kind = schema.get("type")
    if kind == "object":
        return {name: plausible(spec, sub) for name, sub in schema.get("properties", {}).items()}
    if kind == "array":
        return [plausible(spec, schema.get("items", {}))] * max(1, schema.get("minItems", 1))
    if kind == "integer":
        return max(1, schema.get("minimum", 1))
    if kind == "number":
        return float(schema.get("minimum", 0.5))
    if kind == "boolean":
        return False
    return "x" * max(1, schema.get("minLength", 1))


def leaves(value: Any, path: tuple = ()) -> list[tuple]:
    """The path of every scalar in ``value`` (of a list, its first item's)."""
    if isinstance(value, dict):
        found = [path] if path else []
        return found + [p for key, sub in value.items() for p in leaves(sub, (*path, key))]
    if isinstance(value, list):
        return [path] + (leaves(value[0], (*path, 0)) if value else [])
    return [path]


def replaced(value: Any, path: tuple, new: Any) -> Any:
    if not path:
        return new
    head, rest = path[0], path[1:]
    if isinstance(value, dict):
        return {**value, head: replaced(value[head], rest, new)}
    return [replaced(value[0], rest, new), *value[1:]]


def at(value: Any, path: tuple) -> Any:
    for key in path:
        value = value[key]
    return value


def must_refuse(value: Any, was: Any) -> bool:
    """Whether the boundary's rules refuse ``value`` in a field that held ``was``: text with a
    character no text may hold, a number past 64-bit integers or not finite, a value of another
    JSON type. (-0 is a number, None may be a field's "not given", a long text may be allowed.)"""
    if isinstance(value, Raw):
        return value not in ("-0", "-0.0")
    if isinstance(value, str):
        return any(c in value for c in HOSTILE_CHARS) or not isinstance(was, str)
    if isinstance(value, bool):
        return not isinstance(was, bool)
    if isinstance(value, int):
        return not -(2**63) <= value < 2**63 or isinstance(was, bool | str)
    if isinstance(value, list | dict):
        return not isinstance(was, type(value))
    return False


def hostile_for(value: Any) -> tuple[list[Any], st.SearchStrategy | None]:
    """The fixed hostile values for a field now holding ``value``, and a strategy drawing more."""
    if isinstance(value, bool):
        return HOSTILE_BOOLEANS, st.sampled_from(HOSTILE_BOOLEANS)
    if isinstance(value, int | float):
        return HOSTILE_NUMBERS, hostile_numbers
    if isinstance(value, str):
        return [*HOSTILE_TEXT, 1, True], hostile_text
    if isinstance(value, list):
        return [DEEP, [Raw(NAN)], ["\ud800"]], None
    return [DEEP, {"\ud800": 1}, {"\x00": 1}], None


class Store:
    """A digest of everything the server keeps: every table's rows and the artefact files."""

    def __init__(self, client, data_dir) -> None:
        self.client, self.data_dir = client, data_dir

    def digest(self) -> str:
        h = hashlib.sha256()
        with self.client.app.state.sessions() as session:
            for table in Base.metadata.sorted_tables:
                for row in session.execute(select(table)).all():
                    h.update(repr(tuple(row)).encode("utf-8", "backslashreplace"))
        for root, _, files in sorted(os.walk(self.data_dir / "artifacts")):
            for name in sorted(files):
                path = os.path.join(root, name)
                h.update(f"{path}:{os.path.getsize(path)}".encode())
        return h.hexdigest()


def seed_ids(client) -> dict[str, int]:
    demos = client.get("/api/demos", params={"limit": 2}).json()["data"]
    spare = client.post("/api/demos", json=demo_body()).json()["id"]
    targets = client.get("/api/targets", params={"limit": 1}).json()["data"]
    recording = client.post("/api/recordings", json={"arm": "left"}).json()["id"]
    job = client.post("/api/jobs", json={"kind": "augment", "params": {}}).json()["id"]
    return {
        "demo": demos[0]["id"],
        "spare_demo": spare,
        "target": targets[0]["id"],
        "observation": targets[0]["observations"][0]["id"] if targets[0]["observations"] else 1,
        "recording": recording,
        "model": add_model(client),
        "job": job,
    }


def path_value(name: str, ids: dict[str, int]) -> str:
    return str(ids.get(name.removesuffix("_id"), 1)) if name != "name" else "summary.json"


class Prober:
    def __init__(self, client, store: Store, data_dir) -> None:
        self.client, self.store, self.data_dir = client, store, data_dir
        self.failures: list[str] = []
        self.sent = 0
        self.statuses: dict[int, int] = {}
        self.before = store.digest()

    def send(self, method: str, url: str, what: str, must_refuse: bool = False, **request) -> None:
        response = self.client.request(method, url, **request)
        self.sent += 1
        self.statuses[response.status_code] = self.statuses.get(response.status_code, 0) + 1
        body = response.content.decode("utf-8", "replace")
        problem = None
        if response.status_code >= 500:
            problem = f"{response.status_code}: {body[:200]}"
        elif 400 <= response.status_code < 500:
            if response.headers.get("content-type", "").startswith("application/json"):
                try:
                    json.loads(body, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
                except ValueError as error:
                    problem = f"the refusal is not JSON ({error})"
            if str(self.data_dir.resolve()) in body or "/tmp/" in body:
                problem = f"the refusal names a server path: {body[:200]}"
            after = self.store.digest()
            if after != self.before:
                problem = f"refused with {response.status_code} but the store changed: {body[:160]}"
                self.before = after
        else:
            self.before = self.store.digest()
            if must_refuse:
                problem = f"accepted with {response.status_code}"
        if problem:
            self.failures.append(f"{method} {url[:80]} {what}: {problem}")


def body_sender(prober: Prober, method: str, url: str, base: Any, field: tuple) -> Callable[[Any], None]:
    name = "/".join(map(str, field)) or "(body)"

    def send(value: Any) -> None:
        text = to_json(replaced(base, field, value))
        refuse = must_refuse(value, at(base, field))
        what = f"{name}={to_json(value)[:40]}"
        prober.send(method, url, what, must_refuse=refuse, content=text.encode(), headers=JSON)

    return send


def probe_body(prober: Prober, method: str, url: str, base: Any, fields: list[tuple]) -> None:
    for field in fields:
        fixed, drawn = hostile_for(at(base, field))
        send = body_sender(prober, method, url, base, field)
        for value in fixed:
            send(value)
        if drawn is not None:
            settings(
                max_examples=4,
                deadline=None,
                derandomize=True,
                database=None,
                suppress_health_check=list(HealthCheck),
            )(given(drawn)(send))()
    if isinstance(base, dict) and base:
        first = next(iter(base))
        duplicated = to_json(base)[:-1] + f", {json.dumps(first)}: {to_json(base[first])}" + "}"
        prober.send(method, url, f"duplicate key {first}", content=duplicated.encode(), headers=JSON)


JSON = {"content-type": "application/json"}


def test_hostile_values_in_every_field_of_every_operation_are_refused_cleanly(tmp_path):
    data_dir = tmp_path / "data"
    with make_client(
        tmp_path,
        raise_server_exceptions=False,
        workers=0,
        example=True,
        view=True,
        viser_port=free_port(),
        allowed_hosts=["127.0.0.1"],
        robot_connect_s=0.2,
    ) as client:
        spec = client.app.openapi()
        ids = seed_ids(client)
        bodies = valid_bodies(ids)
        prober = Prober(client, Store(client, data_dir), data_dir)
        operations = 0
        for template, ops in spec["paths"].items():
            for method, op in ops.items():
                method = method.upper()
                if (method, template) in SKIP:
                    continue
                operations += 1
                parameters = [p for p in op.get("parameters", []) if p["in"] in ("path", "query")]
                path_names = [p["name"] for p in parameters if p["in"] == "path"]

                def url_with(overrides: dict[str, str], query: str = "", template=template, names=path_names) -> str:
                    url = template
                    for name in names:
                        url = url.replace("{" + name + "}", overrides.get(name, path_value(name, ids)))
                    return url + query

                content = op.get("requestBody", {}).get("content", {})
                json_schema = content.get("application/json", {}).get("schema")
                base = bodies.get((method, template))
                if base is None and json_schema is not None:
                    base = plausible(spec, json_schema)
                request: dict = {} if base is None else {"content": to_json(base).encode(), "headers": JSON}
                for name in path_names:
                    for value in HOSTILE_PATH:
                        prober.send(method, url_with({name: value}), f"path {name}={value}", **request)
                for parameter in (p for p in parameters if p["in"] == "query"):
                    for value in HOSTILE_QUERY:
                        query = f"?{parameter['name']}={quote(value, safe='', errors='surrogatepass')}"
                        prober.send(method, url_with({}, query), f"query {parameter['name']}", **request)
                if json_schema is not None:
                    probe_body(prober, method, url_with({}), base, leaves(base))
                form_schema = content.get("multipart/form-data", {}).get("schema")
                if form_schema is not None:
                    probe_form(prober, method, url_with({}), resolve(spec, form_schema))
        assert operations >= 80
        assert not prober.failures, f"{len(prober.failures)} of {prober.sent} {prober.statuses}:\n" + "\n".join(
            prober.failures[:400]
        )


def probe_form(prober: Prober, method: str, url: str, schema: dict) -> None:
    """Each text field of a form holds a hostile value in turn; the file fields a small file."""
    files, fields = {}, {}
    for name, sub in schema.get("properties", {}).items():
        if sub.get("format") == "binary" or "contentMediaType" in sub or sub.get("type") == "array":
            files[name] = (f"{name}.bin", b"\x89PNG not really")
        else:
            fields[name] = "0.1"
    for name in fields:
        for value in [*HOSTILE_TEXT, "NaN", "1e400", "9223372036854775808", to_json({"a": Raw(NAN)})]:
            data = {**fields, name: value.encode("utf-8", "surrogatepass")}
            prober.send(method, url, f"form {name}", data=data, files=files or None)
