"""Every model's data, exactly (issue: a lab of people): a training job freezes what it learns
from, a model names that snapshot, and training again from it gives the same model to the bit
however the demos were relabelled, trimmed or deleted since. On SQLite and PostgreSQL."""

from __future__ import annotations

import io
import json
import zipfile

import pytest
from sqlalchemy import func, select

from server.domain.snapshots import same_data
from storage.models import DatasetSnapshot, KeptSamples, Model
from tests.api.conftest import make_client
from tests.api.factories import demo_body
from tests.api.test_jobs import wait_for

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

TRAIN = {"model": "gru", "arm": "left", "rows": 600, "epochs": 2, "seed": 3}


def trained(client, params: dict) -> dict:
    job = client.post("/api/jobs", json={"kind": "train", "params": params}).json()
    done = wait_for(client, job["id"])
    assert done["status"] == "succeeded", done["log"]
    [model_id] = done["result"]["model_ids"]
    return client.get(f"/api/models/{model_id}").json()


def test_a_model_trained_again_from_its_snapshot_is_the_same_to_the_bit(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        first = trained(client, TRAIN)
        assert first["snapshot_id"] is not None
        sentence = client.get(f"/api/models/{first['id']}/data").json()
        left = [d for d in client.get("/api/demos", params={"arm": "left", "limit": 500}).json()["data"]]
        assert sentence["sentence"] == (
            f"trained on {len(left)} of {len(left)} demos of the left arm · snapshot {first['snapshot_id']} · "
            "nothing changed since"
        )
        # A week of relabelling: three rejected, one trimmed, one deleted, one added.
        for demo in left[:3]:
            client.patch(f"/api/demos/{demo['id']}", json={"status": "rejected"})
        client.patch(f"/api/demos/{left[3]['id']}", json={"trim": [0.2, left[3]["duration_s"] - 0.2]})
        assert client.delete(f"/api/demos/{left[4]['id']}").status_code == 204
        client.post("/api/demos", json=demo_body())
        after = client.get(f"/api/models/{first['id']}/data").json()
        assert after["changed_since"] == 6 and "· 6 demos changed since" in after["sentence"]
        assert [c["fields"] for c in after["diff"]["demos"]["changed"][:1]] == [{"status": ["new", "rejected"]}]
        assert after["diff"]["demos"]["removed"] == [left[4]["id"]]
        with client.app.state.sessions() as session:
            assert session.get(KeptSamples, left[4]["id"]) is not None  # the deleted demo's samples stay readable

        again = trained(client, {**TRAIN, "snapshot": first["snapshot_id"]})
        assert again["snapshot_id"] == first["snapshot_id"]
        assert again["metrics"]["state_sha256"] == first["metrics"]["state_sha256"]  # the same weights, bit for bit
        assert again["metrics"]["validation_loss"] == first["metrics"]["validation_loss"]
        now = trained(client, TRAIN)  # the data as it is now: another snapshot, another model
        assert now["snapshot_id"] != first["snapshot_id"]
        assert now["metrics"]["state_sha256"] != first["metrics"]["state_sha256"]

        # What Compare says of the data (its figures need evaluated models; this part does not).
        with client.app.state.sessions() as session:
            rows = {m["id"]: session.get(Model, m["id"]) for m in (first, again, now)}
            assert same_data(session, [rows[first["id"]], rows[again["id"]]])["same"] is True
            differ = same_data(session, [rows[first["id"]], rows[now["id"]]])
        assert differ["same"] is False and differ["why"].startswith("different data: 6 demos differ"), differ["why"]


def test_jobs_on_unchanged_data_share_one_snapshot_and_a_snapshot_exports_as_it_was(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        # Planning with the URDF: a job that calibrates first adds a calibration, which is new data.
        one = trained(client, {**TRAIN, "model": "mdc", "robot_model": "urdf"})
        two = trained(client, {**TRAIN, "model": "mdc", "robot_model": "urdf", "seed": 4})
        assert one["snapshot_id"] == two["snapshot_id"]
        with client.app.state.sessions() as session:
            assert session.scalar(select(func.count()).select_from(DatasetSnapshot)) == 1
        demo = client.get("/api/demos", params={"arm": "left", "limit": 1}).json()["data"][0]
        client.patch(f"/api/demos/{demo['id']}", json={"status": "rejected", "tags": ["later"]})
        exported = client.post("/api/exports", json={"format": "json", "snapshot": one["snapshot_id"], "arm": "left"})
        assert exported.status_code == 200
        with zipfile.ZipFile(io.BytesIO(exported.content)) as archive:
            first = json.loads(archive.read(sorted(archive.namelist())[0]))
        labels = first["meta"]["labels"]
        assert labels["demo_id"] == demo["id"] and labels["status"] == "new" and labels["tags"] == []  # as it was
        assert labels["recorded_by"] == "example"
        diff = client.get(f"/api/snapshots/{one['snapshot_id']}/diff").json()
        assert diff["demos"]["changed"] == [
            {"id": demo["id"], "fields": {"status": ["new", "rejected"], "tags": [[], ["later"]]}}
        ]
