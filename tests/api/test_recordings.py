from tests.api.conftest import make_client
from tests.api.factories import demo_body


def test_chunks_resend_gap_finish(client):
    rec = client.post("/api/recordings", json={"arm": "left", "rate_hz": 50, "source": "sim"}).json()
    samples = demo_body()["samples"]
    first = client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples[:20]})
    assert first.json()["samples"] == 20
    again = client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples[:20]})
    assert again.status_code == 200 and again.json()["samples"] == 20  # resent: idempotent
    gap = client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 2, "samples": samples[20:]})
    assert gap.status_code == 409 and "next expected chunk is 1" in gap.json()["detail"]
    client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 1, "samples": samples[20:]})
    demo = client.post(f"/api/recordings/{rec['id']}/finish").json()
    assert demo["sample_count"] == 50 and demo["source"] == "sim" and demo["rate_hz"] == 50
    assert client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 2, "samples": samples}).status_code == 409


def test_an_unfinished_recording_survives_a_restart(tmp_path):
    samples = demo_body()["samples"]
    with make_client(tmp_path, workers=0) as client:
        rec = client.post("/api/recordings", json={"arm": "left"}).json()
        client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples})
    with make_client(tmp_path, workers=0) as client:
        assert client.get(f"/api/recordings/{rec['id']}").json()["samples"] == 50
        assert client.post(f"/api/recordings/{rec['id']}/finish").status_code == 201
