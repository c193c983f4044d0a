"""MkDocs hook: the pages' generated parts, written from the code and the benchmarks' records at
build time so that nothing in the docs is typed twice.

A page asks for one with a marker on a line of its own:

- ``<!-- bench: NAME -->``: the table ``python -m bench NAME`` recorded in ``bench/results/NAME.json``
  (with its command, commit, date and machine), or a note that it has not been recorded yet;
- ``<!-- cli -->``: every ``teachbench`` command with its options, from the typer app;
- ``<!-- openapi -->``: every API operation, from the app's OpenAPI document;
- ``<!-- job-kinds -->``: every registered job kind with its parameters, from the registry.

An unknown marker fails the build.
"""

from __future__ import annotations

import json
import re
import sys
import tempfile
from functools import cache
from pathlib import Path

from mkdocs.exceptions import PluginError

ROOT = Path(__file__).resolve().parents[1]

MARKER = re.compile(r"^<!-- (bench: [a-z_]+|cli|openapi|job-kinds) -->$", re.M)
ANY_MARKER = re.compile(r"^<!-- ([a-z-]+)(: [^ ]+)? -->$", re.M)


def on_startup(command, dirty) -> None:
    if str(ROOT) not in sys.path:  # bench/ is not installed with the package: it is imported from the checkout
        sys.path.insert(0, str(ROOT))


def on_page_markdown(markdown: str, page, config, files) -> str:
    on_startup(None, False)
    for found in ANY_MARKER.finditer(markdown):
        if not MARKER.fullmatch(found.group(0)):
            raise PluginError(f"{page.file.src_path}: unknown marker {found.group(0)!r}")
    return MARKER.sub(lambda m: _generated(m.group(1)), markdown)


def _generated(what: str) -> str:
    if what.startswith("bench: "):
        return bench_table(what.removeprefix("bench: "))
    return {"cli": cli_reference, "openapi": api_reference, "job-kinds": job_kinds}[what]()


def bench_table(name: str) -> str:
    from bench.results import RESULTS_DIR, as_markdown, benches

    if name not in benches():
        raise PluginError(f"no benchmark named {name!r} (bench/results.py)")
    path = RESULTS_DIR / f"{name}.json"
    if not path.exists():
        return f'!!! note "Not recorded yet"\n    `python -m bench {name}` measures it and records it here.'
    return as_markdown(json.loads(path.read_text()))


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def cli_reference() -> str:
    import typer.main

    from server.cli import app

    group = typer.main.get_command(app)
    context = group.context_class(group, info_name="teachbench")
    out = []
    for name in sorted(group.list_commands(context)):  # type: ignore[attr-defined]
        command = group.get_command(context, name)  # type: ignore[attr-defined]
        out += [f"## `teachbench {name}`", "", (command.help or "").strip(), ""]
        rows = []
        for parameter in command.params:  # typer's own copy of click: told apart by kind, not by class
            if parameter.param_type_name == "argument":
                rows.append((parameter.name.upper(), "argument", getattr(parameter, "help", "") or ""))
            elif parameter.param_type_name == "option" and not parameter.hidden:
                rows.append((" / ".join(parameter.opts + parameter.secondary_opts), "option", parameter.help or ""))
        if rows:
            out += ["| name | | what it does |", "|---|---|---|"]
            out += [f"| `{_cell(n)}` | {kind} | {_cell(help)} |" for n, kind, help in rows]
            out.append("")
    return "\n".join(out)


@cache
def _openapi() -> dict:
    from server.app import create_app
    from server.config import Settings

    return create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="teachbench-docs-")))).openapi()


def api_reference() -> str:
    document = _openapi()
    by_tag: dict[str, list[str]] = {}
    for path, operations in document["paths"].items():
        for method, operation in operations.items():
            body = operation.get("requestBody", {}).get("content", {})
            schema = next(iter(body.values()), {}).get("schema", {}) if body else {}
            takes = schema.get("$ref", "").rsplit("/", 1)[-1] or ("a file" if "multipart/form-data" in body else "")
            answers = operation.get("responses", {})
            ok = next((code for code in answers if code.startswith("2")), "")
            content = answers.get(ok, {}).get("content", {})
            returned = next(iter(content.values()), {}).get("schema", {}) if content else {}
            gives = returned.get("$ref", "").rsplit("/", 1)[-1] or returned.get("type", "")
            row = (
                f"| `{method.upper()}` | `{path}` | {_cell(operation.get('summary', ''))} | "
                f"{_cell(takes)} | {ok} {_cell(gives)} |"
            )
            by_tag.setdefault((operation.get("tags") or ["other"])[0], []).append(row)
    out = []
    for tag in sorted(by_tag):
        out += [f"## {tag}", "", "| | path | what | takes | answers |", "|---|---|---|---|---|", *by_tag[tag], ""]
    return "\n".join(out)


def job_kinds() -> str:
    from server.jobs.kinds import KINDS, describe

    pages = {"pipeline": "the Pipeline page", "models": "the Models page", "targets": "the Targets page"}
    out = []
    for name, kind in KINDS.items():
        spec = describe(name)
        started = pages.get(kind.form or "", "the API and the CLI only")
        out += [f"## `{name}`: {spec['title']}", "", spec["description"], "", f"Started from {started}.", ""]
        out += ["| parameter | type | default | range or choices | what it sets |", "|---|---|---|---|---|"]
        for field, entry in spec["fields"].items():
            allowed = entry.get("choices") or entry.get("bounds") or ""
            allowed = ", ".join(map(str, allowed)) if isinstance(allowed, list) else allowed
            default = "required" if entry["default"] is None else json.dumps(entry["default"])
            kind_of = entry["type"] if entry["type"] != "list" else f"list of {entry.get('items', 'string')}"
            out.append(
                f"| `{field}` | {kind_of} | `{_cell(default)}` | {_cell(allowed)} | {_cell(entry['description'])} |"
            )
        out.append("")
    return "\n".join(out)
