import numpy as np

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


def uneven_times(count: int, seed: int = 0) -> list[float]:
    """When a busy link's samples come: 41–44 Hz on average, with a few ticks lost."""
    rng = np.random.default_rng(seed)
    intervals = rng.uniform(0.018, 0.026, count - 1)
    intervals[rng.choice(count - 1, 10, replace=False)] += 0.02  # 10 gaps: a tick lost in each
    return np.concatenate([[0.0], np.cumsum(intervals)]).round(6).tolist()


def test_samples_that_came_unevenly_keep_their_real_duration(client):
    t = np.linspace(0.0, 1.0, 120)
    samples = (np.array([1.2, 0.2, -1.0, -0.6, 0.0]) + np.outer(np.sin(np.pi * t), [0.3, 0.1, 0.2, -0.2, 0.1])).tolist()
    times = uneven_times(len(samples))
    rec = client.post("/api/recordings", json={"arm": "left", "rate_hz": 50, "source": "robot"}).json()
    for seq, start in enumerate(range(0, len(samples), 50)):
        chunk = {"seq": seq, "samples": samples[start : start + 50], "times": times[start : start + 50]}
        assert client.post(f"/api/recordings/{rec['id']}/samples", json=chunk).status_code == 200
    finished = client.post(f"/api/recordings/{rec['id']}/finish").json()
    demo = client.get(f"/api/demos/{finished['id']}").json()
    real = times[-1] - times[0]
    assert 40 < (len(samples) - 1) / real < 45  # what arrived: under 50 Hz
    assert demo["rate_hz"] == 50 and real - 1 / 50 < demo["duration_s"] <= real  # its real length, to a sample
    timing = demo["timing"]
    assert timing["clock"] == "resampled" and timing["arrived"] == 120 and timing["gaps"] == 10
    assert "gaps" in demo["tags"] and "10 samples missed in 10 gaps" in demo["notes"]
    stored = np.array(demo["samples"])
    k = len(stored) // 2  # a resampled sample lies on the motion between the two it fell between
    np.testing.assert_allclose(
        stored[k], [np.interp(k / 50, times, np.array(samples)[:, j]) for j in range(5)], atol=1e-6
    )


def test_even_times_store_the_samples_as_they_came_and_bad_times_are_refused(client):
    samples = demo_body()["samples"]
    even = [k / 50 for k in range(len(samples))]
    created = client.post("/api/demos", json={**demo_body(), "times": even}).json()
    demo = client.get(f"/api/demos/{created['id']}").json()
    assert demo["timing"]["clock"] == "even" and demo["sample_count"] == len(samples) and "gaps" not in demo["tags"]
    rec = client.post("/api/recordings", json={"arm": "left"}).json()
    for times, why in (
        (even[:10], "times for 50 samples"),
        ([0.1] * 50, "times must increase"),
        ([-1.0, *even[1:]], "greater than or equal to 0"),
    ):
        refused = client.post(
            f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples, "times": times}
        )
        assert refused.status_code == 422 and why in refused.text, refused.text
    client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples[:25], "times": even[:25]})
    earlier = client.post(
        f"/api/recordings/{rec['id']}/samples", json={"seq": 1, "samples": samples[25:], "times": even[:25]}
    )
    assert earlier.status_code == 422 and "times must increase" in earlier.text
    untimed = client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 1, "samples": samples[25:]})
    assert untimed.status_code == 422 and "all carry their samples' times, or none does" in untimed.text
    assert client.get(f"/api/recordings/{rec['id']}").json()["samples"] == 25  # nothing refused was kept
