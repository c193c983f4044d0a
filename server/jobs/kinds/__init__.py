"""Every job kind, one module each, registered by name as it is imported (``server.jobs.kind``):
a kind added here is a kind everywhere. What the API, the runner and the CLI ask of a kind by its
name is answered here."""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

from pydantic import ValidationError
from sqlalchemy.orm import Session

from server.jobs.data import targets_per_arm
from server.jobs.kind import KINDS, JobKind
from server.jobs.params import PRESETS, InvalidParams, JobParams, TrainingParams, problem

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")


def job_kind(kind: str) -> JobKind:
    if kind not in KINDS:
        raise InvalidParams(f"kind: {kind!r:.100} is not a job kind (known: {', '.join(sorted(KINDS))})")
    return KINDS[kind]


def validate_params(kind: str, params: dict[str, Any]) -> JobParams:
    """The job's parameters with the preset's values and the defaults filled in; InvalidParams
    names every bad one."""
    model = job_kind(kind).params
    try:
        return model.model_validate(params)
    except ValidationError as error:
        raise InvalidParams("; ".join(problem(kind, model, e) for e in error.errors())) from None


def check_against_data(session: Session, kind: str, params: JobParams) -> None:
    """InvalidParams, when the job is submitted rather than minutes later in a worker, for what the
    stored data cannot give (the kind's own check)."""
    job_kind(kind).check(params, targets_per_arm(session))


def estimate_seconds(kind: str, params: JobParams) -> dict[str, float]:
    """A validated job's rough duration on this kind of machine, by stage, and in total."""
    stages = job_kind(kind).estimate(params)
    return {**stages, "total": sum(stages.values())}


def describe(kind: str) -> dict[str, Any]:
    """A job kind as ``GET /api/jobs/kinds`` gives it: its title, what it does, the page whose form
    starts it, the preset values (for kinds that take a preset) and each field's type, default,
    choices, range and help."""
    model = job_kind(kind).params
    schema = model.model_json_schema()
    fields = {}
    for name, field in model.model_fields.items():
        spec = schema["properties"][name]
        default = field.get_default(call_default_factory=True) if not field.is_required() else None
        entry: dict[str, Any] = {"default": default, "description": field.description or ""}
        if "enum" in spec or "const" in spec:
            entry |= {"type": "choice", "choices": spec.get("enum", [spec.get("const")])}
        elif spec.get("type") == "array":
            items = spec["items"]
            entry |= {"type": "list", "choices": items.get("enum"), "items": items.get("type", "string")}
        else:
            entry["type"] = spec["type"]  # integer, number, boolean
            if "minimum" in spec:
                entry["bounds"] = [spec["minimum"], spec["maximum"]]
        fields[name] = entry
    presets = PRESETS if issubclass(model, TrainingParams) else {}
    return {
        "title": model.title,
        "description": (model.__doc__ or "").strip(),
        "form": KINDS[kind].form,
        "presets": presets,
        "fields": fields,
    }


__all__ = ["KINDS", "check_against_data", "describe", "estimate_seconds", "job_kind", "validate_params"]
