import json
from datetime import datetime

import numpy as np

from server.api.schemas import DemoPublic
from server.core.records import DemoRecord, demo_to_csv, demo_to_json
from tests.api.conftest import add_account
from tests.api.factories import demo_body


def test_create_list_label_delete(client):
    created = client.post("/api/demos", json=demo_body(tags=["first"])).json()
    assert created["sample_count"] == 50 and created["status"] == "new" and abs(created["duration_s"] - 0.98) < 1e-9
    client.post("/api/demos", json=demo_body("right"))
    listed = client.get("/api/demos", params={"arm": "left"}).json()
    assert listed["count"] == 1 and listed["data"] == [created]  # as pydantic renders it, to the timestamp's text
    patch = {
        "status": "accepted",
        "notes": "clean",
        "tags": ["a", "b"],
        "segments": [{"name": "approach", "start_s": 0, "end_s": 0.5}],
    }
    updated = client.patch(f"/api/demos/{created['id']}", json=patch).json()
    assert updated["status"] == "accepted" and updated["segments"][0]["name"] == "approach"
    assert client.get("/api/demos", params={"tag": "b"}).json()["count"] == 1
    assert client.get("/api/demos", params={"status": "accepted"}).json()["count"] == 1
    assert client.get("/api/demos", params={"sort": "-id", "limit": 1}).json()["data"][0]["arm"] == "right"
    detail = client.get(f"/api/demos/{created['id']}").json()
    assert {k: v for k, v in detail.items() if k not in ("samples", "timing", "robot_condition")} == updated
    assert detail["timing"] is None  # posted without its samples' times
    assert detail["robot_condition"] is None  # not recorded on a robot
    assert DemoPublic.model_validate(updated).model_dump(mode="json") == updated  # rendered as pydantic would
    assert len(detail["samples"]) == 50 and len(detail["samples"][0]) == 5
    assert client.delete(f"/api/demos/{created['id']}").status_code == 204
    assert client.get(f"/api/demos/{created['id']}").status_code == 404


def sort_key(demo: dict, column: str):
    value = demo[column]
    return datetime.fromisoformat(value) if column == "created_at" else value


def test_pages_in_every_order_and_filter_add_up_to_the_sorted_matches(client):
    for i in range(11):
        demo = client.post("/api/demos", json=demo_body("left" if i % 3 else "right", task=f"t{i % 4}")).json()
        if i % 2:
            client.patch(f"/api/demos/{demo['id']}", json={"status": "accepted"})
    everything = client.get("/api/demos", params={"limit": 500}).json()["data"]
    for sort in ("id", "created_at", "arm", "status", "task", "suspicion"):
        for descending in (False, True):
            for filters in (
                {},
                {"arm": "left"},
                {"status": "accepted", "task": "t1"},
                {"arm": "right", "status": "new"},
            ):
                matches = [d for d in everything if all(d[k] == v for k, v in filters.items())]
                # ties in the column go by id, ascending, in either direction; a timestamp sorts as
                # a time, not as its text (whose fraction is left out at a whole second)
                matches.sort(key=lambda d: d["id"])
                matches.sort(key=lambda d: sort_key(d, sort), reverse=descending)
                pages = [
                    client.get(
                        "/api/demos",
                        params={**filters, "sort": ("-" if descending else "") + sort, "offset": o, "limit": 4},
                    ).json()
                    for o in range(0, 16, 4)
                ]
                assert [d for page in pages for d in page["data"]] == matches, (sort, descending, filters)
                assert {page["count"] for page in pages} == {len(matches)}


def test_a_demo_reads_back_as_stored_and_an_id_no_row_can_have_is_404(client):
    body = demo_body()
    created = client.post("/api/demos", json=body).json()
    samples = client.get(f"/api/demos/{created['id']}").json()["samples"]
    assert np.array_equal(np.array(samples, np.float32), np.array(body["samples"], np.float32))  # stored as float32
    for missing in (created["id"] + 1, 2**31, 2**63, 0, -1):  # beyond the database's integers too
        refused = client.get(f"/api/demos/{missing}")
        assert refused.status_code == 404 and refused.json()["detail"] == f"no demo with id {missing}"


def test_bad_demos_are_refused_by_name_and_change_nothing(client):
    body = demo_body()
    body["samples"][3] = body["samples"][3][:4]
    assert client.post("/api/demos", json=body).status_code == 422
    body = demo_body()
    body["samples"][7][1] = 3.0
    response = client.post("/api/demos", json=body)
    assert response.status_code == 422 and "LShoulderRoll" in response.json()["detail"]
    assert client.post("/api/demos", json={**demo_body(), "rate_hz": 0}).status_code == 422
    assert client.get("/api/demos").json()["count"] == 0
    assert client.patch("/api/demos/99", json={"notes": "x"}).status_code == 404
    created = client.post("/api/demos", json=demo_body()).json()
    late = {"segments": [{"name": "grasp", "start_s": 0.5, "end_s": 5.0}]}
    refused = client.patch(f"/api/demos/{created['id']}", json={**late, "notes": "with a late segment"})
    assert refused.status_code == 422 and "ends after the demo" in refused.json()["detail"]
    assert client.get(f"/api/demos/{created['id']}").json()["notes"] == ""  # none of the edit was kept
    assert client.get(f"/api/demos/{created['id']}/history").json()["count"] == 0
    assert client.patch(f"/api/demos/{created['id']}", json={"notes": "fine"}).status_code == 200  # no lock left held
    assert client.get("/api/demos", params={"sort": "colour"}).status_code == 422


def test_import_many_files_all_or_nothing(client):
    body = demo_body()
    import numpy as np

    demo = DemoRecord("left", 50.0, np.array(body["samples"]))
    other = DemoRecord("left", 50.0, np.array(demo_body(samples=60)["samples"]))
    files = [
        ("files", ("a.csv", demo_to_csv(demo), "text/csv")),
        ("files", ("b.json", demo_to_json(other), "application/json")),
    ]
    imported = client.post("/api/demos/import", files=files).json()
    assert imported["count"] == 2
    broken = json.loads(demo_to_json(demo))
    broken["samples"][2] = [0, 0, 0]
    files = [
        (
            "files",
            ("c.csv", demo_to_csv(DemoRecord("left", 50.0, np.array(demo_body(samples=70)["samples"]))), "text/csv"),
        ),
        ("files", ("d.json", json.dumps(broken), "application/json")),
    ]
    response = client.post("/api/demos/import", files=files)
    assert response.status_code == 422 and "d.json" in response.json()["detail"]
    assert client.get("/api/demos").json()["count"] == 2


def test_uploads_over_the_limit_are_413(tmp_path):
    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0, max_upload_mb=0.001) as client:
        response = client.post("/api/demos/import", files=[("files", ("big.csv", b"x" * 5000, "text/csv"))])
        assert response.status_code == 413


def test_writes_need_the_token_when_one_is_set(tmp_path):
    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0, token="s3cret") as client:
        assert client.post("/api/demos", json=demo_body()).status_code == 401
        assert client.get("/api/demos").status_code == 200
        ok = client.post("/api/demos", json=demo_body(), headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 201


def test_a_template_takes_demos_recorded_at_different_rates(client):
    fast = client.post("/api/demos", json=demo_body(samples=100)).json()
    slow = client.post("/api/demos", json={**demo_body(samples=50), "rate_hz": 25}).json()
    template = client.post("/api/templates", json={"demo_ids": [fast["id"], slow["id"]]})
    assert template.status_code == 201, template.text
    assert abs(template.json()["duration_s"] - 99 / 50) < 0.1  # both demos last ~2 s


def test_segment_proposals_learn_from_labelled_demos_and_wait_to_be_accepted(tmp_path):
    import numpy as np

    from server.learning.segmentation import teacher_segments
    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0, example=True) as client:
        demos = client.get("/api/demos", params={"arm": "left", "limit": 6}).json()["data"]
        refused = client.post("/api/demos/segment-proposals", json={})
        assert refused.status_code == 409 and "label the segments of a few demos" in refused.json()["detail"]
        for demo in demos[:3]:  # the user labels three
            samples = np.array(client.get(f"/api/demos/{demo['id']}").json()["samples"])
            segments = teacher_segments("left", samples, demo["rate_hz"])
            assert client.patch(f"/api/demos/{demo['id']}", json={"segments": segments}).status_code == 200
        made = client.post("/api/demos/segment-proposals", json={"demo_ids": [demos[4]["id"]]}).json()
        assert made["trained_on"] == 3 and made["order"] == ["reach", "grasp"] and made["proposed"] == 1
        assert made["held_out"]["demos"] == 3 and made["held_out"]["window_accuracy"] > 0.5
        proposed = client.get(f"/api/demos/{demos[4]['id']}").json()
        assert [s["name"] for s in proposed["proposed_segments"]] == ["reach", "grasp"]
        assert proposed["segments"] == []  # a proposal is not a label until accepted
        assert client.get(f"/api/demos/{demos[5]['id']}").json()["proposed_segments"] == []  # not asked for
        accepted = client.patch(
            f"/api/demos/{demos[4]['id']}",
            json={"segments": proposed["proposed_segments"], "proposed_segments": []},
        ).json()
        assert accepted["segments"] == proposed["proposed_segments"] and accepted["proposed_segments"] == []
        missing = client.post("/api/demos/segment-proposals", json={"demo_ids": [99999]})
        assert missing.status_code == 404 and "99999" in missing.json()["detail"]


def test_bulk_changes_add_and_remove_tags_all_or_nothing(client):
    ids = [client.post("/api/demos", json=demo_body(tags=tags)).json()["id"] for tags in (["good", "smooth"], [])]
    done = client.post("/api/demos/bulk", json={"ids": ids, "add_tags": ["recheck"], "status": "accepted"}).json()
    assert done == {"updated": 2}
    assert [client.get(f"/api/demos/{i}").json()["tags"] for i in ids] == [["good", "smooth", "recheck"], ["recheck"]]
    client.post("/api/demos/bulk", json={"ids": ids, "remove_tags": ["smooth", "nothing"]})
    assert [client.get(f"/api/demos/{i}").json()["tags"] for i in ids] == [["good", "recheck"], ["recheck"]]
    refused = client.post("/api/demos/bulk", json={"ids": [*ids, 999], "status": "rejected"})
    assert refused.status_code == 404 and "999" in refused.json()["detail"]
    assert {client.get(f"/api/demos/{i}").json()["status"] for i in ids} == {"accepted"}  # nothing changed
    assert client.post("/api/demos/bulk", json={"ids": [], "status": "rejected"}).status_code == 422
    assert client.post("/api/demos/bulk", json={"ids": ids, "add_tags": [""]}).status_code == 422


def test_a_demo_moved_to_the_other_arm_is_checked_against_it_and_known_as_its_motion(client):
    path = np.zeros((30, 5))
    path[:, 0] = np.linspace(0.2, 1.0, 30)  # rolls of 0 fit either arm (within the encoders' tolerance)
    demo = client.post("/api/demos", json={"arm": "left", "rate_hz": 50, "samples": path.tolist()}).json()
    unfit = client.post("/api/demos", json=demo_body("left")).json()
    refused = client.patch(f"/api/demos/{unfit['id']}", json={"arm": "right"})
    assert refused.status_code == 422 and "the samples do not fit the right arm" in refused.json()["detail"]
    moved = client.patch(f"/api/demos/{demo['id']}", json={"arm": "right"})
    assert moved.status_code == 200 and moved.json()["arm"] == "right"
    history = client.get(f"/api/demos/{demo['id']}/history").json()["data"]
    assert [entry["changes"] for entry in history] == [{"arm": ["left", "right"]}]

    def upload(arm):
        file = ("files", ("same.csv", demo_to_csv(DemoRecord(arm, 50.0, path)), "text/csv"))
        return client.post("/api/demos/import", files=[file])

    assert f"same.csv is the same motion as demo {demo['id']} " in upload("right").json()["detail"]
    assert upload("left").status_code == 201  # no longer the left arm's motion


def test_the_same_motion_imported_again_is_refused_unless_asked_for(client):
    import numpy as np

    demo = DemoRecord("left", 50.0, np.array(demo_body()["samples"]))
    first = client.post("/api/demos/import", files=[("files", ("a.csv", demo_to_csv(demo), "text/csv"))]).json()
    again = client.post("/api/demos/import", files=[("files", ("copy.json", demo_to_json(demo), "application/json"))])
    assert again.status_code == 409 and again.json()["code"] == "duplicate_motion"  # what a client acts on
    assert f"copy.json is the same motion as demo {first['data'][0]['id']}" in again.json()["detail"]
    twice = [
        ("files", (f"{n}.csv", demo_to_csv(DemoRecord("left", 50.0, np.array(demo_body(samples=40)["samples"])))))
        for n in "xy"
    ]
    assert "are the same motion" in client.post("/api/demos/import", files=twice).json()["detail"]
    assert client.get("/api/demos").json()["count"] == 1  # nothing added by either
    kept = client.post(
        "/api/demos/import",
        params={"allow_duplicates": "true"},
        files=[("files", ("copy.json", demo_to_json(demo), "application/json"))],
    )
    assert kept.status_code == 201 and client.get("/api/demos").json()["count"] == 2


def test_an_odd_demo_is_flagged_and_listed_first_by_suspicion(tmp_path):
    import numpy as np

    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0, example=True) as client:
        first = client.get("/api/demos", params={"arm": "left", "limit": 1}).json()["data"][0]
        samples = np.array(client.get(f"/api/demos/{first['id']}").json()["samples"])
        slow = np.repeat(samples, 4, axis=0)  # the same path at a quarter of the speed: 4× as long
        odd = client.post("/api/demos", json={"arm": "left", "rate_hz": 50, "samples": slow.tolist()}).json()
        result = client.post("/api/demos/suspicions").json()
        assert result["scored"] == 97 and result["flagged"] >= 1
        listed = client.get("/api/demos", params={"sort": "-suspicion", "limit": 1}).json()["data"][0]
        assert listed["id"] == odd["id"]
        assert any("it lasts" in reason for reason in listed["suspicion_reasons"])


def test_a_trim_keeps_the_samples_and_is_what_templates_use(client):
    body = demo_body(samples=100)
    import numpy as np

    demo = client.post("/api/demos", json=body).json()
    whole = client.post("/api/templates", json={"demo_ids": [demo["id"]]}).json()
    trimmed = client.patch(f"/api/demos/{demo['id']}", json={"trim": [0.2, 1.0]}).json()
    assert (trimmed["trim_start_s"], trimmed["trim_end_s"]) == (0.2, 1.0) and trimmed["sample_count"] == 100
    stored = np.array(client.get(f"/api/demos/{demo['id']}").json()["samples"])
    np.testing.assert_allclose(stored, body["samples"], atol=1e-6)  # nothing lost
    template = client.post("/api/templates", json={"demo_ids": [demo["id"]]}).json()
    assert template["duration_s"] <= 0.8 + 1e-9 < whole["duration_s"]  # the span only
    for bad in ([1.0, 0.2], [0.1, 99.0], [0.5]):
        refused = client.patch(f"/api/demos/{demo['id']}", json={"trim": bad})
        assert refused.status_code == 422 and "trim" in str(refused.json()["detail"])
    undone = client.patch(f"/api/demos/{demo['id']}", json={"trim": []}).json()
    assert undone["trim_start_s"] is None and undone["trim_end_s"] is None


def test_an_export_carries_the_trim_its_segments_on_the_trimmed_clock(client):
    import io
    import zipfile

    import numpy as np

    body = demo_body(samples=101)  # 2 s at 50 Hz
    demo = client.post("/api/demos", json=body).json()
    segments = [
        {"name": "before", "start_s": 0.0, "end_s": 0.3},  # wholly trimmed off
        {"name": "approach", "start_s": 0.3, "end_s": 1.2},  # cut at the trim's start
        {"name": "grasp", "start_s": 1.2, "end_s": 1.6},
    ]
    client.patch(f"/api/demos/{demo['id']}", json={"trim": [0.5, 1.5], "segments": segments}).raise_for_status()
    exported = client.post("/api/exports", json={"format": "json", "ids": [demo["id"]]})
    (member,) = zipfile.ZipFile(io.BytesIO(exported.content)).namelist()
    client.delete(f"/api/demos/{demo['id']}")
    back = client.post("/api/demos/import", files=[("files", ("t.zip", exported.content, "application/zip"))]).json()
    (imported,) = back["data"]
    samples = np.array(client.get(f"/api/demos/{imported['id']}").json()["samples"])
    np.testing.assert_allclose(samples, np.array(body["samples"])[25:76], atol=1e-6)  # 0.5 s to 1.5 s
    assert [(s["name"], s["start_s"], s["end_s"]) for s in imported["segments"]] == [
        ("approach", 0.0, 0.7),
        ("grasp", 0.7, 1.0),
    ]


def test_a_demo_on_the_templates_clock_is_its_motion_inside_the_trim(client):
    import numpy as np

    from server.robot.kinematics import rest_posture

    rest = rest_posture("left")
    moving = np.linspace(rest, rest + np.array([-0.5, 0.3, 0.2, 0.1, 0.3]), 50)
    held = (np.repeat(rest[None], 30, 0), moving, np.repeat(moving[-1][None], 30, 0))  # holds at both ends
    samples = np.vstack(held)
    demo = client.post("/api/demos", json={"arm": "left", "rate_hz": 50, "samples": samples.tolist()}).json()
    whole = client.get(f"/api/demos/{demo['id']}").json()["samples"]
    motion = np.array(client.get(f"/api/demos/{demo['id']}", params={"span": "motion"}).json()["samples"])
    template = client.post("/api/templates", json={"demo_ids": [demo["id"]]}).json()
    assert len(whole) == 110 and 50 <= len(motion) < 80  # most of the 60 samples of holds left out
    assert abs((len(motion) - 1) / 50 - template["duration_s"]) < 1e-9  # the span the template averages
    np.testing.assert_allclose(motion[[0, -1]], np.array(template["samples"])[[0, -1]], atol=1e-6)
    assert client.get(f"/api/demos/{demo['id']}", params={"span": "trimmed"}).status_code == 422


def test_every_label_change_is_kept_with_who_when_and_what(client, lab):
    """Who made a change is the signed-in account (never a header a client sets)."""
    jurgen = add_account(client, "Jürgen", "reviewer")
    demo = client.post("/api/demos", json=demo_body(tags=["first"]), headers=lab["teacher"]).json()
    history = f"/api/demos/{demo['id']}/history"
    assert client.get(history, headers=lab["viewer"]).json() == {"data": [], "count": 0}
    spoofed = {**jurgen, "X-Reviewer": "someone-else"}  # no longer read
    client.patch(f"/api/demos/{demo['id']}", json={"status": "accepted", "task": "grasp-cube"}, headers=spoofed)
    client.patch(f"/api/demos/{demo['id']}", json={"status": "accepted"}, headers=jurgen)  # changes nothing
    bulk = {"ids": [demo["id"]], "status": "rejected", "add_tags": ["shaky"]}
    client.post("/api/demos/bulk", json=bulk, headers=lab["reviewer"])
    changes = client.get(history, headers=lab["viewer"]).json()
    assert changes["count"] == 2
    newest, first = changes["data"]
    assert first["by"] == "Jürgen" and first["changes"] == {"status": ["new", "accepted"]}  # the task was already so
    assert newest["by"] == "rita" and newest["changes"] == {
        "tags": [["first"], ["first", "shaky"]],
        "status": ["accepted", "rejected"],
    }
    assert first["at"] <= newest["at"]
    unknown = client.get("/api/demos/999999/history", headers=lab["viewer"])
    assert unknown.status_code == 404 and unknown.json()["code"] == "not_found"
    assert client.delete(f"/api/demos/{demo['id']}", headers=lab["reviewer"]).status_code == 403  # an admin's
    assert client.delete(f"/api/demos/{demo['id']}", headers=lab["admin"]).status_code == 204
    from storage.models import LabelChange

    with client.app.state.sessions() as session:
        assert session.query(LabelChange).count() == 0  # gone with its demo


def test_many_demos_are_deleted_in_one_request_all_or_none(client):
    ids = [client.post("/api/demos", json=demo_body(samples=50 + i)).json()["id"] for i in range(3)]
    refused = client.post("/api/demos/bulk-delete", json={"ids": [ids[0], 999_999]})
    assert refused.status_code == 404 and "999999" in refused.json()["detail"]
    assert client.get("/api/demos").json()["count"] == 3  # none deleted
    assert client.post("/api/demos/bulk-delete", json={"ids": ids[:2]}).json() == {"deleted": 2}
    assert [d["id"] for d in client.get("/api/demos").json()["data"]] == [ids[2]]
