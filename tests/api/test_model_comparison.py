"""GET /api/models/compare: evaluated generators of one arm with intervals, pairwise tests and
significance groups, read from their evaluation reports."""

import json

import numpy as np

from tests.api.factories import add_model

XY = np.random.default_rng(0).uniform(0.1, 0.3, (60, 2)).round(4).tolist()


def evaluated(client, kind: str, errors: list[float], loop: tuple[int, int] | None, xy=XY) -> int:
    """A generator row with an evaluation report holding ``errors`` at placements ``xy`` and, with
    ``loop`` (successes, trials), closed-loop counts on and off the grid."""
    report = f"evaluate/{kind}"
    metrics = {}
    if loop:
        half = {"successes": loop[0] // 2, "trials": loop[1] // 2}
        metrics["closed_loop"] = {where: {"left": half} for where in ("on_grid", "off_grid")}
    model_id = add_model(client, kind, "left", artifact=f"{report}/{kind}.pt", report=report, metrics=metrics)
    folder = client.app.state.artifacts.path(report)
    folder.mkdir(parents=True, exist_ok=True)
    entry = {"name": f"{report}/{kind}.pt", "bench": {"between": {"xy": xy, "mm": errors}}}
    (folder / "report.json").write_text(json.dumps({"models": [entry]}))
    return model_id


def test_generators_evaluated_on_the_same_placements_are_compared_pair_by_pair(client):
    rng = np.random.default_rng(1)
    base = rng.uniform(2, 6, 60)
    good = evaluated(client, "mdc", base.tolist(), (24, 24))
    same = evaluated(client, "promp", (base + rng.normal(0, 0.05, 60)).tolist(), (23, 24))
    poor = evaluated(client, "gru", (base + 4).tolist(), (10, 24))
    found = client.get("/api/models/compare", params={"ids": [good, same, poor]})
    assert found.status_code == 200, found.text
    result = found.json()
    assert result["between_mm"]["paired"] and result["between_mm"]["test"].startswith("Wilcoxon")
    groups = result["between_mm"]["groups"]
    assert groups[str(good)] == groups[str(same)] != groups[str(poor)]
    loop = result["closed_loop"]["groups"]
    assert loop[str(good)] == loop[str(same)] != loop[str(poor)]
    rows = {row["id"]: row for row in result["models"]}
    low, high = rows[good]["between_mm"]["ci"]
    assert low <= rows[good]["between_mm"]["median"] <= high and rows[good]["between_mm"]["cases"] == 60
    assert rows[poor]["closed_loop"]["on_grid"]["trials"] == 12
    separated = {frozenset((p["a"], p["b"])) for p in result["between_mm"]["pairs"] if p["better"]}
    assert separated == {
        frozenset((str(good), str(poor))),
        frozenset((str(same), str(poor))),
    }


def test_different_placements_are_compared_as_independent_samples(client):
    a = evaluated(client, "mdc", [1.0] * 30 + [2.0] * 30, None)
    b = evaluated(client, "gmr", [5.0] * 60, None, xy=[[x + 0.001, y] for x, y in XY])
    result = client.get("/api/models/compare", params={"ids": [a, b]}).json()
    assert not result["between_mm"]["paired"] and result["between_mm"]["test"].startswith("Mann")
    assert result["between_mm"]["pairs"][0]["better"] == str(a)
    assert "closed_loop" not in result  # neither ran the loop


def test_what_cannot_be_compared_is_refused_with_the_reason(client):
    left = evaluated(client, "mdc", [1.0] * 60, None)
    right = add_model(client, "mdc", "right")
    selector = add_model(client, "svm", None)
    unevaluated = add_model(client, "gru", "left")
    cases = {
        (left,): (422, "ids"),
        (left, left): (422, "two or more different models"),
        (left, right): (422, "one arm at a time"),
        (left, selector): (422, "hand selectors"),
        (left, unevaluated): (409, "no evaluation report"),
        (left, 999_999): (404, "999999"),
    }
    for ids, (status, words) in cases.items():
        answer = client.get("/api/models/compare", params={"ids": list(ids)})
        assert answer.status_code == status and words in answer.text, (ids, answer.text)
