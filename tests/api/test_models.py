from tests.api.factories import add_model


def serving(client) -> dict[int, bool]:
    return {m["id"]: m["serving"] for m in client.get("/api/models").json()["data"]}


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
    assert serving(client)[newer]  # no accepted one left: the newest not rejected
    client.patch(f"/api/models/{newer}", json={"decision": "rejected"})
    assert serving(client)[gru]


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
