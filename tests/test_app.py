import io
import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import METHODS, allowed_methods, create_app
from server.config import Settings
from server.robot.vision import decode_image

BASE = "http://127.0.0.1"  # a Host the server answers


@pytest.fixture
def client(tmp_path):
    with TestClient(
        create_app(Settings(data_dir=tmp_path / "data", example=True, workers=0, view=False)), base_url=BASE
    ) as c:
        yield c


def test_health_and_robot_facts(client):
    assert client.get("/api/health").json()["status"] == "ok"
    facts = client.get("/api/robot").json()
    assert facts["arms"]["left"]["joints"][0] == "LShoulderPitch" and len(facts["placements"]) == 24


def test_render_then_detect_round_trip(client):
    response = client.get("/api/robot/camera.png", params={"head_pitch": 0.137, "head_yaw": 0.397, "placement": 20})
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    assert decode_image(response.content).shape == (240, 320, 3)
    mark = client.post("/api/robot/detect", files={"image": ("r.png", response.content, "image/png")}).json()
    assert abs(mark["cx"] - 0.5003) < 0.01 and abs(mark["cy"] - 0.2816) < 0.01  # as in the example target p20


def test_bad_requests_name_the_problem(client):
    response = client.get("/api/robot/camera.png", params={"head_pitch": 2.0})
    assert response.status_code == 422 and "head_pitch" in str(response.json()["detail"])
    no_cube = client.get("/api/robot/camera.png", params={"head_pitch": 0.2})
    response = client.post("/api/robot/detect", files={"image": ("n.png", no_cube.content, "image/png")})
    assert response.status_code == 422 and "no mark" in response.json()["detail"]
    response = client.post("/api/robot/detect", files={"image": ("x.png", b"garbage", "image/png")})
    assert response.status_code == 422 and "PNG or JPEG" in response.json()["detail"]


def test_upload_limit(tmp_path):
    settings = Settings(data_dir=tmp_path, max_upload_mb=0.001, workers=0, view=False)
    with TestClient(create_app(settings), base_url=BASE) as c:
        big = io.BytesIO(np.zeros(5000, np.uint8).tobytes())
        response = c.post("/api/robot/detect", files={"image": ("big.png", big, "image/png")})
    assert response.status_code == 413


def test_the_example_data_is_loaded_once_and_the_web_ui_served(tmp_path, client):
    assert client.get("/api/demos").json()["count"] == 96
    targets = client.get("/api/targets", params={"limit": 500}).json()
    assert targets["count"] == 24 and sum(len(t["observations"]) for t in targets["data"]) == 120
    first = targets["data"][0]
    image = client.get(f"/api/targets/{first['id']}/observations/{first['observations'][0]['id']}/image")
    assert image.status_code == 200 and image.content[:4] == b"\x89PNG"
    with TestClient(
        create_app(Settings(data_dir=tmp_path / "data", example=True, workers=0, view=False)), base_url=BASE
    ) as again:
        assert again.get("/api/demos").json()["count"] == 96  # not loaded twice
    assert "teachbench" in client.get("/").text


def test_a_method_a_path_does_not_take_is_a_405_naming_those_it_does(tmp_path):
    """A path of its own is not an id of a templated one (PATCH /api/demos/bulk is not demo 'bulk'),
    and a GET to a POST-only path is not the web UI's 404 (issue: schemathesis conformance)."""
    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0) as client:
        # Made at start, before the first API request, not in it.
        assert client.app.state.remembered_methods.cache_info().currsize == 1
        for template, operations in client.get("/openapi.json").json()["paths"].items():  # the contract's methods
            example = re.sub(r"\{[^}/]+\}", "1", template)
            assert allowed_methods(client.app, example) == [m for m in METHODS if m.lower() in operations], template
        for method, path, allowed in (
            ("PATCH", "/api/demos/bulk", "POST"),
            ("GET", "/api/exports", "POST"),
            ("OPTIONS", "/api/jobs/estimate", "POST"),
            ("GET", "/api/recordings/1/finish", "POST"),
            ("PUT", "/api/demos/1", "GET, PATCH, DELETE"),
            ("PUT", "/api/demos/1", "GET, PATCH, DELETE"),  # as answered the first time
            ("PUT", f"/api/demos/{'9' * 200}", "GET, PATCH, DELETE"),  # too long to be remembered
        ):
            answer = client.request(method, path)
            assert (answer.status_code, answer.headers["allow"]) == (405, allowed), (method, path)
        assert client.get("/api/no-such-thing").status_code == 404
        remembered = client.app.state.remembered_methods
        for demo_id in range(1100):  # paths a client makes up fill no more than the bound (1024)
            assert client.put(f"/api/demos/{demo_id}").status_code == 405
        assert remembered.cache_info().currsize == 1024
        before = remembered.cache_info()
        assert client.put(f"/api/demos/{'9' * 200}").status_code == 405
        assert remembered.cache_info() == before  # a long path is matched, never kept


def test_each_refusal_answers_its_status_and_code_on_the_event_loop():
    """Every domain refusal is answered with its status, message and code, by a coroutine: Starlette
    runs a sync exception handler in a worker thread, a hop per 404/409/412/422."""
    import inspect

    from fastapi import FastAPI

    from server.app import add_error_handlers
    from server.config import Settings
    from server.core.records import FormatError
    from server.domain.errors import Conflict, Invalid, NotFound, Stale
    from server.jobs.params import InvalidParams
    from server.serving import NoModel

    refusals = {
        "not-found": (NotFound("no demo 7"), 404, "not_found"),
        "no-model": (NoModel("no trained hand selector"), 409, "no_model"),
        "conflict": (Conflict("that motion is stored", "duplicate_motion"), 409, "duplicate_motion"),
        "stale": (Stale("demo 7 changed"), 412, "stale"),
        "format": (FormatError("samples: not finite"), 422, "invalid"),
        "params": (InvalidParams("params.epochs: too many"), 422, "invalid_params"),
        "invalid": (Invalid("the cube is off the bench"), 422, "invalid"),
    }
    app = FastAPI()
    app.state.settings = Settings()  # the handlers keep its data folder's paths out of messages
    add_error_handlers(app)

    @app.get("/{name}")
    def refuse(name: str):
        raise refusals[name][0]

    assert all(inspect.iscoroutinefunction(handler) for handler in app.exception_handlers.values())
    with TestClient(app) as client:
        for name, (error, status, code) in refusals.items():
            answer = client.get(f"/{name}")
            assert (answer.status_code, answer.json()) == (status, {"detail": str(error), "code": code}), name


@pytest.mark.live  # a server in a process of its own: not in make test-fast
def test_a_server_has_its_compiled_code_before_it_answers(tmp_path):
    """In a fresh process (where nothing has called them yet), starting the app compiles or loads
    each numba function predict uses, in the one version a request's arrays take."""
    import subprocess
    import sys

    script = f"""
from fastapi.testclient import TestClient
from server.app import create_app
from server.config import Settings
from server.learning import generators
from server.robot import camera, kinematics

kernels = (kinematics._fk_batch, kinematics._grasp_ik, camera._meet_plane, generators._top_layer_states)
before = [len(k.signatures) for k in kernels]
with TestClient(create_app(Settings(data_dir={str(tmp_path / "data")!r}, example=False, workers=0, view=False))):
    print(before, [len(k.signatures) for k in kernels])
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[0, 0, 0, 0] [1, 1, 1, 1]"
