from tests.api.factories import add_model


def serving(client) -> dict[int, bool]:
    assert_predicts_one_query_agrees(client)
    return {m["id"]: m["serving"] for m in client.get("/api/models").json()["data"]}


def assert_predicts_one_query_agrees(client) -> None:
    """Predict asks what serves every role in one query (``serving_records``): for each role it
    must name the model that asking the role alone does, or both say none does."""
    from server.serving import NoModel, served, serving_records

    def named(session, arm, recorded):
        try:
            return served(session, arm, recorded)
        except NoModel as error:
            return str(error)

    with client.app.state.sessions() as session:
        recorded = serving_records(session)
        for arm in (None, "left", "right"):
            assert named(session, arm, recorded) == named(session, arm, None), arm


def test_predict_serves_the_accepted_generator_per_arm_else_the_newest_not_rejected(client):
    gru = add_model(client, "gru", "left")
    gmr = add_model(client, "gmr", "left")
    right = add_model(client, "mdc", "right")
    selector = add_model(client, "svm", None)
    assert serving(client) == {gru: False, gmr: True, right: True, selector: True}  # newest by default

    accepted = client.patch(f"/api/models/{gru}", json={"decision": "accepted", "decision_note": "smoothest"}).json()
    assert accepted["decision"] == "accepted" and accepted["decision_note"] == "smoothest" and accepted["serving"]
    assert accepted["decided_at"] is not None
    newer = add_model(client, "nsp", "left")
    assert serving(client)[gru] and not serving(client)[newer]  # an accepted model outlives newer ones

    client.patch(f"/api/models/{gmr}", json={"decision": "accepted"})  # one accepted per arm
    assert client.get(f"/api/models/{gru}").json()["decision"] is None
    assert serving(client) == {gru: False, gmr: True, right: True, selector: True, newer: False}

    client.patch(f"/api/models/{gmr}", json={"decision": "rejected", "decision_note": "grazes the bench"})
    assert serving(client)[gru]  # the one that served before it, not the newest
    client.patch(f"/api/models/{newer}", json={"decision": "rejected"})
    assert serving(client)[gru]


def stored_by_a_job(client, kind: str, arm: str | None, job_id: int) -> int:
    """A model row as a job leaves it: stored, and what serves recorded."""
    from server.serving import serve_new_models
    from storage.models import Model

    model_id = add_model(client, kind, arm)
    with client.app.state.sessions() as session:
        serve_new_models(session, [session.get(Model, model_id)], job_id)
        session.commit()
    return model_id


def test_what_serves_never_changes_unsaid_and_a_withdrawal_goes_back_to_what_served_before(client):
    def now() -> dict:
        assert_predicts_one_query_agrees(client)
        return {s["role"]: s for s in client.get("/api/serving").json()["data"]}

    assert now()["left"]["model_id"] is None and "no trained left-arm generator" in now()["left"]["reason"]
    gru = stored_by_a_job(client, "gru", "left", 1)
    assert (now()["left"]["model_id"], now()["left"]["kind"]) == (gru, "gru")
    assert now()["left"]["reason"] == "trained by job 1: the newest left-arm generator, and none is accepted"
    client.patch(f"/api/models/{gru}", json={"decision": "accepted", "decision_note": "smooth"})
    assert now()["left"]["reason"] == "accepted by local: smooth"
    mdc = stored_by_a_job(client, "mdc", "left", 2)  # a new pipeline finishes: the accepted one keeps serving
    assert now()["left"]["model_id"] == gru
    client.patch(f"/api/models/{mdc}", json={"decision": "accepted"})
    assert now()["left"]["model_id"] == mdc
    client.patch(f"/api/models/{mdc}", json={"decision": None})  # withdrawn: back to the GRU, not the newest
    left = now()["left"]
    assert (
        left["model_id"] == gru
        and left["reason"]
        == f"acceptance of model {mdc} withdrawn: back to the left-arm generator that served before it"
    )
    assert [m for m in client.get("/api/models").json()["data"] if m["serving"] and m["arm"] == "left"][0]["id"] == gru
    since = left["since"]
    client.patch(f"/api/models/{mdc}", json={"decision": "rejected"})  # not serving: nothing changes
    assert now()["left"]["model_id"] == gru and now()["left"]["since"] == since
    client.patch(f"/api/models/{gru}", json={"decision": "rejected"})
    assert now()["left"]["model_id"] is None  # every left-arm generator rejected
    selector = stored_by_a_job(client, "svm", None, 3)
    assert now()["selector"]["model_id"] == selector and now()["right"]["model_id"] is None


def test_a_decision_is_validated_and_an_unknown_model_is_404(client):
    model = add_model(client)
    bad = client.patch(f"/api/models/{model}", json={"decision": "maybe"})
    assert bad.status_code == 422 and "decision" in str(bad.json()["detail"])
    assert client.patch("/api/models/999", json={"decision": "accepted"}).status_code == 404
    assert client.get(f"/api/models/{model}").json()["decision"] is None  # unchanged


def test_with_every_generator_of_an_arm_rejected_nothing_is_served_and_the_api_says_why(client):
    model = add_model(client)
    client.patch(f"/api/models/{model}", json={"decision": "rejected"})
    refused = client.get("/api/models/teach-next", params={"arm": "left"})
    assert refused.status_code == 409 and "not rejected" in refused.json()["detail"]


def test_a_served_model_this_version_cannot_load_is_a_clear_409_not_a_crash(client):
    """A hand selector pickled by an older teachbench is never unpickled: predict says which model
    it is and what to do, and changes nothing."""
    from tests.api.factories import prediction_body

    add_model(client, "gru", "left")
    add_model(client, "mdc", "right")
    selector = add_model(client, "svm", None, artifact="train/old/hand-selector.pkl")
    old = client.app.state.artifacts.path("train/old/hand-selector.pkl")
    old.parent.mkdir(parents=True, exist_ok=True)
    old.write_bytes(b"\x80\x04not to be unpickled")
    refused = client.post("/api/predict", json=prediction_body())
    assert refused.status_code == 409 and refused.json()["code"] == "no_model"
    assert (
        f"model {selector} (svm)" in refused.json()["detail"]
        and "train the hand selector again" in refused.json()["detail"]
    )
