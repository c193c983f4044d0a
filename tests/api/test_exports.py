import io
import zipfile
from pathlib import Path

from tests.api.conftest import make_client
from tests.exchange.test_lerobot import FIXTURE


def zipped(directory: Path, prefix: str = "") -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for path in sorted(directory.rglob("*")):
            if path.is_file():
                archive.write(path, prefix + path.relative_to(directory).as_posix())
    return buffer.getvalue()


def test_lerobot_out_and_back_in_keeps_the_motion_and_the_labels(tmp_path):
    with make_client(tmp_path, workers=0, example=True) as client:
        demos = client.get("/api/demos", params={"arm": "left", "limit": 3}).json()["data"]
        ids = [d["id"] for d in demos]
        client.patch(f"/api/demos/{ids[0]}", json={"status": "accepted", "tags": ["good"], "notes": "clean"})
        response = client.post("/api/exports", json={"format": "lerobot", "ids": ids})
        assert response.status_code == 200 and response.headers["content-type"] == "application/zip"
        names = zipfile.ZipFile(io.BytesIO(response.content)).namelist()
        assert {"meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/teachbench.json"} <= set(names)
        for i in ids:
            client.delete(f"/api/demos/{i}")
        back = client.post("/api/demos/import", files=[("files", ("set.zip", response.content, "application/zip"))])
        assert back.status_code == 201 and back.json()["count"] == 3
        first = back.json()["data"][0]
        assert (first["status"], first["tags"], first["notes"]) == ("accepted", ["good"], "clean")
        assert [d["sample_count"] for d in back.json()["data"]] == [d["sample_count"] for d in demos]


def test_the_dataset_lerobot_wrote_imports(tmp_path):
    with make_client(tmp_path, workers=0) as client:
        files = [("files", ("pepper.zip", zipped(FIXTURE, "lerobot_v3_pepper/"), "application/zip"))]
        imported = client.post("/api/demos/import", files=files).json()
        assert imported["count"] == 3 and sum(d["sample_count"] for d in imported["data"]) == 501
        assert {d["task"] for d in imported["data"]} == {"grasp the cube with the left arm", "reach above the cube"}
        assert {d["rate_hz"] for d in imported["data"]} == {50.0}


def test_exports_that_cannot_be_made_say_why_and_bad_zips_are_refused(tmp_path):
    with make_client(tmp_path, workers=0, example=True) as client:
        both = client.post("/api/exports", json={"format": "lerobot"})
        assert both.status_code == 422 and "left and right arms separately" in both.json()["detail"]
        none = client.post("/api/exports", json={"format": "csv", "tag": "no-such-tag"})
        assert none.status_code == 422 and "nothing to export" in none.json()["detail"]
        csv = client.post("/api/exports", json={"format": "csv", "arm": "right", "status": "new"})
        assert len(zipfile.ZipFile(io.BytesIO(csv.content)).namelist()) == 48
        evil = io.BytesIO()
        with zipfile.ZipFile(evil, "w") as archive:
            archive.writestr("meta/info.json", "{}")
            archive.writestr("../escape.txt", "x")
        refused = client.post("/api/demos/import", files=[("files", ("evil.zip", evil.getvalue()))])
        assert refused.status_code == 422 and "outside the dataset" in refused.json()["detail"]
        bomb = io.BytesIO()
        with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("meta/info.json", "{}")
            archive.writestr("data/big.bin", b"\0" * (600 * 2**20))
        refused = client.post("/api/demos/import", files=[("files", ("bomb.zip", bomb.getvalue()))])
        assert refused.status_code == 422 and "MB unpacked" in refused.json()["detail"]
        assert client.get("/api/demos").json()["count"] == 96  # nothing added
