"""The job-kind registry: a kind is one module; the API, the runner, the CLI's options and the web
UI's forms read the registry, so a kind registered here (as a module in server/jobs/kinds/ would
register itself) is a kind everywhere."""

import json
from typing import ClassVar

import pytest
from pydantic import Field
from sqlalchemy import select

from server.core.files import atomic_write
from server.jobs.data import arms_of, targets_per_arm
from server.jobs.kind import KINDS, JobKind
from server.jobs.kinds import describe, estimate_seconds, validate_params
from server.jobs.params import Arm, InvalidParams, JobParams
from server.jobs.runner import run_job
from storage.models import Job, usable_demos
from tests.api.conftest import make_client


class CountParams(JobParams):
    """How many demos each arm has to learn from."""

    title: ClassVar[str] = "Count the usable demos"
    arm: Arm = Field("both", description="left, right or both.")
    at_least: int = Field(1, ge=0, le=1_000, description="Fewer than this on an arm refuses the job.")


def run_count(session, work, params: CountParams, progress, data) -> dict:
    counts = {arm: len(data.usable_demos(arm)) for arm in arms_of(params)}  # read from the job's snapshot
    atomic_write(work.path / "counts.json", json.dumps(counts).encode())
    progress(1.0, f"counted {sum(counts.values())} demos", None)
    return {"counts": counts, "report": work.relative}


def check_count(params: CountParams, targets_per_arm: dict[str, int]) -> None:
    if params.at_least > 100:
        raise InvalidParams("params.at_least: more demos than any lab's example data")


COUNT = JobKind(
    "count",
    CountParams,
    run_count,
    lambda params: {"counting": 0.5 * len(arms_of(params))},
    check_count,
    position=50,
)


@pytest.fixture
def client(tmp_path):
    with make_client(tmp_path, workers=0) as c:
        yield c


@pytest.fixture
def count_kind(monkeypatch):
    monkeypatch.setitem(KINDS, "count", COUNT)
    return COUNT


def test_a_registered_kind_is_offered_validated_estimated_queued_and_run(tmp_path, count_kind):
    with make_client(tmp_path, workers=0, example=True) as client:
        kinds = client.get("/api/jobs/kinds").json()
        assert kinds["count"]["title"] == "Count the usable demos" and kinds["count"]["form"] == "pipeline"
        assert kinds["count"]["fields"]["at_least"] == {
            "default": 1,
            "description": "Fewer than this on an arm refuses the job.",
            "type": "integer",
            "bounds": [0, 1000],
        }
        bad = client.post("/api/jobs", json={"kind": "count", "params": {"at_least": "many"}})
        assert bad.status_code == 422 and "params.at_least" in bad.json()["detail"]
        refused = client.post("/api/jobs", json={"kind": "count", "params": {"at_least": 500}})
        assert refused.status_code == 422 and "any lab's example data" in refused.json()["detail"]
        body = {"kind": "count", "params": {"arm": "left"}}
        assert client.post("/api/jobs/estimate", json=body).json() == {"counting": 0.5, "total": 0.5}
        job = client.post("/api/jobs", json=body).json()
        # Every kind takes ``snapshot``: the data it learns from (0: as it is when the job begins).
        assert (job["status"], job["params"]) == ("queued", {"snapshot": 0, "arm": "left", "at_least": 1})

        run_job(client.app.state.sessions, client.app.state.artifacts, job["id"])

        done = client.get(f"/api/jobs/{job['id']}").json()
        assert done["status"] == "succeeded", done["log"]
        with client.app.state.sessions() as session:
            left = len(session.scalars(usable_demos("left")).all())
            assert session.get(Job, job["id"]).result["counts"] == {"left": left} and left > 0


def test_an_unregistered_kind_is_refused_naming_the_known_ones(client):
    answer = client.post("/api/jobs", json={"kind": "count", "params": {}})
    (problem,) = answer.json()["detail"]
    assert answer.status_code == 422 and problem["loc"] == ["body", "kind"]
    assert "'count' is not a job kind" in problem["msg"] and "pipeline" in problem["msg"]
    with pytest.raises(InvalidParams, match="not a job kind"):
        validate_params("count", {})


def test_the_cli_takes_a_registered_kind_s_params_as_options(count_kind):
    import inspect

    from server.cli import job_options

    seen = []
    command = job_options("count")(lambda params: seen.append(params))
    assert [p.name for p in inspect.signature(command).parameters.values()] == ["snapshot", "arm", "at_least"]
    command(snapshot=None, arm="right", at_least=None)
    assert seen == [CountParams(arm="right", at_least=1)]


def test_every_kind_describes_itself_and_estimates_its_defaults(client):
    """What the forms and the docs read of each registered kind; every kind whose defaults make a
    job estimates it in seconds."""
    with client.app.state.sessions() as session:
        counts = targets_per_arm(session)
    assert set(counts) == {"left", "right"}
    for name, kind in KINDS.items():
        described = describe(name)
        assert described["title"] and described["description"] and described["fields"], name
        required = [field for field, spec in kind.params.model_fields.items() if spec.is_required()]
        if required:  # a kind that names models (sequential) has no defaults to estimate
            continue
        stages = estimate_seconds(name, validate_params(name, {}))
        assert stages["total"] == sum(v for k, v in stages.items() if k != "total") >= 0, name
    listed = list(KINDS)
    assert listed[:3] == ["pipeline", "train", "augment"]  # the Pipeline page's order
    assert {kind.form for kind in KINDS.values()} == {"pipeline", "models", "targets"}


def test_the_job_row_keeps_only_what_its_kind_validated(tmp_path, count_kind):
    with make_client(tmp_path, workers=0) as client:
        job = client.post("/api/jobs", json={"kind": "count", "params": {"at_least": 3.0}}).json()
        with client.app.state.sessions() as session:
            (row,) = session.scalars(select(Job).where(Job.id == job["id"])).all()
            assert row.params == {"snapshot": 0, "arm": "both", "at_least": 3}


def test_a_job_s_method_settings_are_checked_against_the_method_and_reach_its_training():
    params = validate_params("train", {"model": "act", "method_settings": {"act": {"width": 128, "heads": 8}}})
    job, _ = params.training_settings("act")
    assert job.settings == {"width": 128, "heads": 8}
    assert params.training_settings("gmr")[0].settings == {}  # another method trains on its defaults
    refusals = {
        "unknown method": ({"transformer": {}}, "'transformer' has no settings a job may change"),
        "a method without settings": ({"gru": {"hidden": 3}}, "'gru' has no settings"),
        "an unknown setting": ({"act": {"colour": 1}}, "act: colour: Unexpected keyword argument"),
        "a switch as a number": ({"act": {"width": True}}, "act: width: Input should be a valid integer"),
        "text as a number": ({"gmr": {"components": "24"}}, "gmr: components: Input should be a valid integer"),
        "out of range": ({"act": {"width": 4096}}, "act: width: Input should be less than or equal to 1024"),
        "a rule across two": ({"act": {"width": 10}}, "act: width 10 is not a multiple of heads 4"),
        "not an object": ({"act": 3}, "params.method_settings"),
    }
    for case, (settings, message) in refusals.items():
        with pytest.raises(InvalidParams, match="params.method_settings") as refused:
            validate_params("study", {"methods": ["act"], "method_settings": settings})
        assert message in str(refused.value), case


def test_model_ids_past_what_a_database_holds_are_refused_naming_the_field():
    for kind, key in (("sequential", "first"), ("evaluate", "model_ids")):
        params = {"first": [1], "second": [2]} if kind == "sequential" else {}
        for hostile in (2**31, 2**63 - 1, 0, True):
            with pytest.raises(InvalidParams, match=f"params.{key}"):
                validate_params(kind, {**params, key: [hostile]})
