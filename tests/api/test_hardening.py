"""One client must not freeze, fill or write past the server: malformed and oversized input, cross-site
writes, tokens, stable ids, listing without decoding (issue: hardening)."""

import io
import json
import zipfile

import numpy as np
import pytest
from sqlalchemy import text

from server.core.records import MAX_SAMPLES, DemoRecord, demo_to_csv
from server.robot.kinematics import rest_posture
from tests.api.conftest import make_client
from tests.api.factories import demo_body, png_declaring


def npz_bytes(compress: bool = True, **arrays) -> bytes:
    out = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(out, **arrays)
    return out.getvalue()


def npy_header_only(shape: tuple[int, ...]) -> bytes:
    """An .npy member that declares ``shape`` (float64) but holds no data."""
    out = io.BytesIO()
    np.lib.format.write_array_header_1_0(out, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return out.getvalue()


def good_npz() -> bytes:
    return npz_bytes(arm=np.array("left"), rate_hz=np.array(50.0), samples=np.array(demo_body()["samples"]))


def corrupt_deflate() -> bytes:
    data = bytearray(good_npz())
    data[len(data) // 2 : len(data) // 2 + 40] = b"\xff" * 40
    return bytes(data)


def zip_with(name: str, member: bytes) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        archive.writestr(name, member)
    return out.getvalue()


BAD_FILES = {
    "empty.npz": (b"", "not an NPZ archive"),
    "really-npy.npz": (npy_header_only((3, 5)), "not an NPZ archive"),
    "truncated.npz": (good_npz()[:200], "not an NPZ archive"),
    "corrupt.npz": (corrupt_deflate(), "unreadable"),
    "huge-shape.npz": (zip_with("samples.npy", npy_header_only((10**9, 5))), "more than"),
    "pickle.npz": (npz_bytes(samples=np.array([object()] * 5, dtype=object).reshape(1, 5)), "pickles"),
    "wide-field.csv": (b"# arm: left\n# rate_hz: 50\ntime_s,a\n0," + b"1" * 140_000 + b"\n", "not readable CSV"),
    "meta-str.json": (json.dumps({**demo_body(), "meta": "abc"}).encode(), "meta must be an object"),
    "meta-list.json": (json.dumps({**demo_body(), "meta": [1, 2]}).encode(), "meta must be an object"),
    "meta-int.json": (json.dumps({**demo_body(), "meta": 5}).encode(), "meta must be an object"),
    "joints-int.json": (json.dumps({**demo_body(), "joints": 5}).encode(), "joints must be the list"),
    "huge-number.json": (
        json.dumps({**demo_body(), "samples": [[1, 2, 3, 4, 5]]}).replace("[1, 2", "[" + "1" * 400 + ", 2").encode(),
        "samples.0.0: an integer of 400 digits is outside the 64-bit integers",
    ),
    "overflow.json": (
        b'{"arm": "left", "rate_hz": 50, "samples": [[1e400, 0, 0, 0, 0]]}',
        "samples.0.0: inf is not a finite",
    ),
    "deep.json": (b"[" * 100_000 + b"]" * 100_000, "nested deeper than"),
    "bomb.npz": (
        npz_bytes(samples=np.zeros((10_000_000, 5)), arm=np.array("left"), rate_hz=np.array(50.0)),
        "decompression bomb",
    ),
    "long.npz": (
        npz_bytes(
            samples=np.random.default_rng(0).uniform(-1e-3, 1e-3, (100_000, 5)),
            arm=np.array("left"),
            rate_hz=np.array(50.0),
        ),
        "30 min",
    ),
}


@pytest.mark.parametrize("name", BAD_FILES)
def test_a_bad_demo_file_is_a_4xx_naming_the_problem_and_stores_nothing(client, name):
    data, message = BAD_FILES[name]
    response = client.post("/api/demos/import", files=[("files", (name, data))])
    assert 400 <= response.status_code < 500 and message in response.json()["detail"], response.text[:300]
    assert client.get("/api/demos").json()["count"] == 0


def test_a_good_npz_still_imports(client):
    response = client.post("/api/demos/import", files=[("files", ("ok.npz", good_npz()))])
    assert response.status_code == 201 and response.json()["data"][0]["sample_count"] == 50


@pytest.mark.parametrize("size", [(20_000, 20_000), (100_000, 100_000)])
def test_an_image_declaring_too_many_pixels_is_refused_before_decoding(client, size):
    for path in ("/api/robot/detect",):
        response = client.post(path, files={"image": ("big.png", png_declaring(*size), "image/png")})
        assert response.status_code == 422 and "pixels" in response.json()["detail"]
    target = client.post("/api/targets", json={"arm": "left", "joints": rest_posture("left").tolist()}).json()
    response = client.post(
        f"/api/targets/{target['id']}/observations",
        data={"head_pitch": "0.2", "head_yaw": "0"},
        files={"image": ("big.png", png_declaring(*size), "image/png")},
    )
    assert response.status_code == 422 and not client.get(f"/api/targets/{target['id']}").json()["observations"]


def test_bodies_over_the_limit_are_refused_before_parsing(client):
    big = b'{"arm": "left", "samples": [' + b"[0,0,0,0,0]," * 2_000_000 + b"[0,0,0,0,0]]}"
    response = client.post("/api/demos", content=big, headers={"content-type": "application/json"})
    assert response.status_code == 413 and "MB limit" in response.json()["detail"]
    assert client.get("/api/demos").json()["count"] == 0


def test_a_demo_longer_than_30_minutes_is_refused(client):
    response = client.post("/api/demos", json={**demo_body(samples=10), "rate_hz": 1.0, "samples": [[0] * 5] * 1801})
    assert response.status_code == 422 and "30 minutes" in response.json()["detail"]
    assert MAX_SAMPLES == 900_000  # 30 min at the highest accepted rate


def test_rates_outside_the_accepted_range_are_refused(client):
    for rate in (1e-320, 0.5, 1e6):
        response = client.post("/api/demos", json={**demo_body(), "rate_hz": rate})
        assert response.status_code == 422 and "rate_hz" in str(response.json()["detail"])
        assert client.post("/api/recordings", json={"arm": "left", "rate_hz": rate}).status_code == 422


def test_with_a_token_writes_need_it_and_it_is_checked_before_the_body(tmp_path):
    with make_client(tmp_path, workers=0, token="s3cret") as client:
        big = b"x" * (30 * 2**20)
        response = client.post("/api/demos", content=big, headers={"content-type": "application/json"})
        assert response.status_code == 401  # not 413: the body was never read
        assert client.post("/api/demos", json=demo_body()).status_code == 401
        for scheme in ("Bearer", "bearer", "BEARER"):
            ok = client.post("/api/demos", json=demo_body(), headers={"Authorization": f"{scheme} s3cret"})
            assert ok.status_code == 201
        assert client.get("/api/demos").json()["count"] == 3  # reads need no token


def test_cross_site_writes_and_foreign_hosts_are_refused(client):
    evil = {"Origin": "http://evil.example"}
    assert client.post("/api/demos", json=demo_body(), headers=evil).status_code == 403
    files = [("files", ("a.csv", demo_to_csv(DemoRecord("left", 50.0, np.array(demo_body()["samples"])))))]
    assert client.post("/api/demos/import", files=files, headers=evil).status_code == 403
    assert client.post("/api/demos", json=demo_body(), headers={"Sec-Fetch-Site": "cross-site"}).status_code == 403
    assert client.get("/api/demos", headers={"Host": "rebound.example:8000"}).status_code == 403
    assert client.get("/api/demos").json()["count"] == 0
    same = client.post("/api/demos", json=demo_body(), headers={"Origin": "http://127.0.0.1"})
    assert same.status_code == 201


def test_listing_reads_counts_from_columns_not_samples(tmp_path):
    with make_client(tmp_path, workers=0) as client:
        demo = client.post("/api/demos", json=demo_body(samples=120)).json()
        recording = client.post("/api/recordings", json={"arm": "left"}).json()
        client.post(f"/api/recordings/{recording['id']}/samples", json={"seq": 0, "samples": demo_body()["samples"]})
        with client.app.state.sessions() as session:  # blobs no decoder could read
            session.execute(text("UPDATE demo_samples SET data = :junk"), {"junk": b"\x00"})
            session.execute(text("UPDATE recording_chunk SET data = :junk"), {"junk": b"\x00"})
            session.commit()
        (listed,) = client.get("/api/demos").json()["data"]
        assert listed["sample_count"] == 120 and listed["duration_s"] == pytest.approx(119 / 50)
        (open_recording,) = client.get("/api/recordings").json()
        assert open_recording["chunks"] == 1 and open_recording["samples"] == 50
        assert demo["created_at"].endswith("Z") and listed["created_at"] == demo["created_at"]


def test_demo_detail_can_be_downsampled_for_plotting(client):
    demo = client.post("/api/demos", json=demo_body(samples=1001)).json()
    full = client.get(f"/api/demos/{demo['id']}").json()["samples"]
    plotted = client.get(f"/api/demos/{demo['id']}", params={"max_points": 100}).json()["samples"]
    assert len(plotted) == 100 and plotted[0] == full[0] and plotted[-1] == full[-1]


def test_job_params_are_checked_deeply_and_jobs_can_be_deleted(client):
    nested: list = []
    for _ in range(600):
        nested = [nested]
    for params in (
        {"model_ids": nested},
        {"model_ids": ["1"]},
        {"model_ids": list(range(1, 500))},
        {"off_grid": 10**9},
    ):
        response = client.post("/api/jobs", json={"kind": "evaluate", "params": params})
        assert response.status_code == 422 and "params" in str(response.json()["detail"])
    for params in ({"max_minutes": 1e9}, {"rows": 10**12}, {"epochs": 2.5}, {"learning_rate": 0}, {"model": ["gru"]}):
        assert client.post("/api/jobs", json={"kind": "train", "params": params}).status_code == 422
    assert client.get("/api/jobs").json()["count"] == 0
    job = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 3}}).json()
    assert client.get("/api/jobs").status_code == 200
    assert client.delete(f"/api/jobs/{job['id']}").status_code == 204
    assert client.get(f"/api/jobs/{job['id']}").status_code == 404
    assert client.delete(f"/api/jobs/{job['id']}").status_code == 404


def test_deleted_ids_are_never_handed_out_again(client):
    first = client.post("/api/demos", json=demo_body()).json()["id"]
    second = client.post("/api/demos", json=demo_body()).json()["id"]
    client.delete(f"/api/demos/{second}")
    assert client.post("/api/demos", json=demo_body()).json()["id"] == second + 1 > first


def test_observations_can_be_deleted(client):
    target = client.post(
        "/api/targets",
        json={
            "arm": "left",
            "joints": rest_posture("left").tolist(),
            "observations": [{"cx": 0.5, "cy": 0.3, "head_pitch": 0.2, "head_yaw": 0.1}] * 2,
        },
    ).json()
    first = target["observations"][0]["id"]
    assert client.delete(f"/api/targets/{target['id']}/observations/{first}").status_code == 204
    assert [o["id"] for o in client.get(f"/api/targets/{target['id']}").json()["observations"]] == [first + 1]
    assert client.delete(f"/api/targets/{target['id'] + 1}/observations/{first + 1}").status_code == 404


def test_a_405_names_every_method_the_path_takes(client):
    response = client.put("/api/demos/1")
    assert response.status_code == 405 and set(response.headers["allow"].split(", ")) == {"GET", "PATCH", "DELETE"}
    assert client.post("/api/nothing-here").status_code == 404


@pytest.mark.sqlite_only("WAL checkpoints and VACUUM of the SQLite file; PostgreSQL's autovacuum does this itself")
def test_the_database_gives_space_back_after_large_deletes(tmp_path):
    from storage.db import compact, make_engine

    with make_client(tmp_path, workers=0) as client:
        ids = [client.post("/api/demos", json=demo_body(samples=20_000)).json()["id"] for _ in range(10)]
        engine = make_engine(client.app.state.settings.db_url)
        compact(engine)
        database = tmp_path / "data" / "teachbench.db"
        full = database.stat().st_size
        for demo_id in ids:
            client.delete(f"/api/demos/{demo_id}")
        compact(engine)
        assert database.stat().st_size < full / 4
        assert not (tmp_path / "data" / "teachbench.db-wal").exists() or (
            (tmp_path / "data" / "teachbench.db-wal").stat().st_size == 0
        )
        engine.dispose()


def test_detect_can_answer_no_mark_as_an_answer_for_live_previews(client):
    render = client.get("/api/robot/camera.png", params={"head_pitch": 0.0, "head_yaw": 0.45})  # no cube
    files = {"image": ("render.png", render.content, "image/png")}
    assert client.post("/api/robot/detect", files=files).status_code == 422
    lenient = client.post("/api/robot/detect", params={"missing_ok": "true"}, files=files).json()
    assert lenient["found"] is False and lenient["reason"]
    junk = {"image": ("x.png", b"not an image", "image/png")}
    assert client.post("/api/robot/detect", params={"missing_ok": "true"}, files=junk).status_code == 422


def test_labels_have_the_same_limits_whichever_way_they_come_in(client):
    """A task PostgreSQL's VARCHAR(64) would refuse, notes without end, an object as notes: refused
    by the API and by every import alike."""

    created = client.post("/api/demos", json=demo_body()).json()["id"]
    assert client.patch(f"/api/demos/{created}", json={"task": "t" * 65}).status_code == 422
    assert client.patch(f"/api/demos/{created}", json={"notes": "n" * 20_001}).status_code == 422
    assert client.patch(f"/api/demos/{created}", json={"tags": ["x" * 65]}).status_code == 422
    as_object = json.dumps({**demo_body(), "notes": {"a": 1}}).encode()
    long_task = json.dumps({**demo_body(), "task": "t" * 65}).encode()
    for name, data, problem in (("o.json", as_object, "notes must be text"), ("t.json", long_task, "more than 64")):
        refused = client.post("/api/demos/import", files=[("files", (name, data))])
        assert refused.status_code == 422 and problem in refused.json()["detail"]
    assert client.get("/api/demos").json()["count"] == 1


@pytest.mark.parametrize("kind", ["json", "multipart"])
def test_a_chunked_body_over_the_limit_is_a_413_not_a_parse_error(tmp_path, kind):
    """No Content-Length to refuse up front: the limit is met while the body streams in."""

    def json_body():
        yield b'{"arm": "left", "samples": ['
        yield from [b"[0,0,0,0,0],"] * 200_000
        yield b"[0,0,0,0,0]]}"

    def multipart_body():
        yield b'--XX\r\nContent-Disposition: form-data; name="files"; filename="a.csv"\r\n\r\n'
        yield from [b"0,0,0,0,0,0\n"] * 200_000
        yield b"\r\n--XX--\r\n"

    route, body, content_type = {
        "json": ("/api/demos", json_body, "application/json"),
        "multipart": ("/api/demos/import", multipart_body, "multipart/form-data; boundary=XX"),
    }[kind]
    with make_client(tmp_path, workers=0, max_upload_mb=1, max_request_mb=1) as client:
        answer = client.post(route, content=body(), headers={"content-type": content_type})
        assert answer.status_code == 413 and "larger than the 1 MB limit" in answer.json()["detail"]
        assert client.get("/api/demos").json()["count"] == 0


def npz_declaring(samples: int) -> bytes:
    """An NPZ whose ``samples`` header declares ``samples`` × 5 float64 and holds none of them."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (samples, 5)})
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w") as npz:
        npz.writestr("samples.npy", header.getvalue())  # magic, length and header; no data
    return archive.getvalue()


def test_files_that_declare_more_samples_than_an_import_holds_are_refused_before_any_is_read(client):
    files = [("files", (f"d{i}.npz", npz_declaring(800_000), "application/octet-stream")) for i in range(3)]
    refused = client.post("/api/demos/import", files=files)
    # Had a file been read, its missing samples would be the complaint: the headers alone refuse them.
    assert refused.status_code == 422 and "3 files: the files declare 2,400,000 samples" in refused.json()["detail"]
    assert client.get("/api/demos").json()["count"] == 0
