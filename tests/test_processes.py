"""The API from several processes on one port: they start and stop together with the primary, an
API process answers from the database and forwards the 3D view and the robot link to the primary."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from server.app import Primary, create_app
from server.config import Settings
from server.primary_only import PRIMARY_ONLY
from server.processes import settings_environment
from tests.live import LiveServer, free_port
from tests.waits import HANG_S, until

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live


def api_processes(pid: int) -> list[int]:
    """The API processes the primary ``pid`` started (their command names server.processes)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes()
        except (OSError, IndexError):
            continue
        if parent == pid and b"server.processes" in command:
            found.append(int(entry.name))
    return found


def listeners(port: int) -> set[int]:
    """The processes with a socket listening on ``port`` (from /proc/net/tcp and their descriptors)."""
    inodes = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1].endswith(f":{port:04X}") and fields[3] == "0A":  # 0A: LISTEN
            inodes.add(f"socket:[{fields[9]}]")
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if any(os.readlink(fd) in inodes for fd in (entry / "fd").iterdir()):
                    found.add(int(entry.name))
            except OSError:
                continue
    return found


def start_serving(tmp_path, port: int, view_port: int) -> subprocess.Popen:
    """``teachbench serve --processes 2``, answering: the port is answered once both API
    processes listen, the primary beside them on loopback."""
    env = {**os.environ, "TEACHBENCH_VISER_PORT": str(view_port)}
    command = [sys.executable, "-m", "server.cli", "serve", "--processes", "2"]
    server = subprocess.Popen(
        [*command, "--data-dir", str(tmp_path), "--port", str(port)], env=env, stdout=subprocess.DEVNULL
    )

    def healthy():
        try:
            return httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=HANG_S).json()
        except httpx.TransportError:
            return None

    until(healthy, "the server answers")
    return server


def test_serve_with_two_processes_answers_on_one_port_and_stops_them_together(tmp_path):
    port, view_port = free_port(), free_port()
    server = start_serving(tmp_path, port, view_port)
    try:
        url = f"http://127.0.0.1:{port}"
        health = httpx.get(f"{url}/api/health", timeout=HANG_S).json()
        children = api_processes(server.pid)
        assert len(children) == 2
        assert listeners(port) == set(children)  # answered at all only once both listen (the primary not)
        assert health["viser_port"] == view_port
        created = httpx.post(f"{url}/api/targets", json={"arm": "left", "joints": [1.0, 0.2, -1.0, -0.5, 0.0]})
        assert created.status_code == 201
        for _ in range(20):  # new connections each time: the kernel spreads them over both processes
            with httpx.Client(base_url=url, timeout=HANG_S) as fresh:
                assert fresh.get("/api/targets").json()["count"] == 1  # one database behind both
                assert fresh.get("/api/health").json()["viser_port"] == view_port
                assert fresh.get("/api/link").json()["connected"] is False  # the primary's link, wherever it landed
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=HANG_S) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal once shut down
        for child in children:
            until(lambda child=child: _state(child) == b"Z", "the API processes end too")
    finally:
        server.kill()


def test_api_processes_end_when_their_primary_is_killed(tmp_path):
    server = start_serving(tmp_path, free_port(), free_port())
    children = api_processes(server.pid)
    server.kill()  # no shutdown of its own: the API processes notice that it is gone
    server.wait(timeout=HANG_S)
    for child in children:
        until(lambda child=child: _state(child) == b"Z", "an API process outlives its killed primary")


def _state(pid: int) -> bytes:
    """A process's state letter; Z (a zombie, or reaped already) once it has ended."""
    try:
        return Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except OSError:
        return b"Z"


def test_an_api_process_forwards_the_view_and_the_link_to_the_primary(tmp_path):
    primary = LiveServer(tmp_path / "primary", view=True, viser_port=free_port(), workers=0).start()
    try:
        settings = Settings(data_dir=tmp_path / "primary", view=False, workers=0)
        app = create_app(settings, primary=Primary(primary.url, settings.viser_port))
        with TestClient(app, base_url="http://127.0.0.1") as api:
            assert api.get("/api/link").json() == httpx.get(f"{primary.url}/api/link").json()
            refused = api.post("/api/view/show", json={"what": "demo"})  # the primary's own refusal, passed on
            assert refused.status_code == 422 and "needs its id" in refused.json()["detail"]
            missing = api.post("/api/view/show", json={"what": "demo", "id": 999})
            assert missing.status_code == 404 and missing.json()["code"] == "not_found"
            # The mouth camera's render needs the simulated scene, which the primary alone holds.
            image = api.get("/api/robot/camera.png", params={"placement": 3})
            assert (
                image.status_code == 200
                and image.content == httpx.get(f"{primary.url}/api/robot/camera.png", params={"placement": 3}).content
            )
            assert api.get("/api/demos").json() == {"data": [], "count": 0}  # the rest it answers itself
    finally:
        primary.stop()


def test_an_api_process_gets_the_primarys_settings_from_its_environment(tmp_path, monkeypatch):
    settings = Settings(data_dir=tmp_path, token="s3cret", allowed_hosts=["lab.example"], port=9123, max_upload_mb=5)
    for name in [k for k in os.environ if k.startswith("TEACHBENCH_")]:
        monkeypatch.delenv(name)
    for name, value in settings_environment(settings).items():
        monkeypatch.setenv(name, value)
    again = Settings()
    assert again.data_dir == tmp_path.resolve() and again.token == "s3cret" and again.port == 9123
    assert again.allowed_hosts == ["lab.example"] and again.max_upload_mb == 5
    assert (again.view, again.workers, again.example) == (False, 0, False)  # those stay with the primary


def test_the_primary_refuses_to_start_when_its_api_process_cannot(tmp_path, monkeypatch):
    from server import processes

    monkeypatch.setattr(processes.sys, "executable", "/bin/false")
    companions = processes.ApiProcesses(Settings(data_dir=tmp_path), 1, "http://127.0.0.1:1")
    with pytest.raises(RuntimeError, match="did not start"):
        companions.start(None)


# Run in a fresh interpreter as an API process (``server.processes`` builds its app so): the
# lab's mix of requests and a few more, then the modules it imported, as JSON on stdout.
API_PROCESS_WORKLOAD = """
import json, sys
from fastapi.testclient import TestClient
from server.app import Primary
from server.config import Settings
from server.processes import api_process_app

body, primary_url = json.loads(sys.argv[1]), sys.argv[2]
app = api_process_app(Settings(), Primary(primary_url, None))
answers = {}
with TestClient(app, base_url="http://127.0.0.1") as client:
    demo = client.get("/api/demos", params={"limit": 5}).json()["data"][0]
    for name, method, path, payload in [
        ("health", "GET", "/api/health", None),
        ("list demos", "GET", "/api/demos?limit=25&sort=-created_at&arm=left", None),
        ("get demo", "GET", f"/api/demos/{demo['id']}", None),
        ("PATCH labels", "PATCH", f"/api/demos/{demo['id']}", {"notes": "checked from an API process"}),
        ("predict", "POST", "/api/predict", body),
        ("models", "GET", "/api/models", None),
        ("serving", "GET", "/api/serving", None),
        ("targets", "GET", "/api/targets", None),
        ("job kinds", "GET", "/api/jobs/kinds", None),
        ("submit a job", "POST", "/api/jobs", {"kind": "train", "params": {"model": "promp", "arm": "left"}}),
        ("jobs", "GET", "/api/jobs", None),
        ("openapi", "GET", "/openapi.json", None),
    ]:
        answer = client.request(method, path, json=payload)
        answers[name] = [answer.status_code, answer.json() if name == "predict" else None]
print(json.dumps({"answers": answers, "modules": sorted(sys.modules)}))
"""


def run_as_api_process(settings: Settings, body: dict, primary_url: str) -> dict:
    """API_PROCESS_WORKLOAD in a fresh interpreter on ``settings``' data, beside the primary at
    ``primary_url``: its answers by name ([status, the predict's JSON]) and the top-level modules
    it imported."""
    env = {**os.environ, **settings_environment(settings), "PYTHONPATH": str(Path.cwd())}
    done = subprocess.run(
        [sys.executable, "-c", API_PROCESS_WORKLOAD, json.dumps(body), primary_url],
        env=env,
        capture_output=True,
        text=True,
        timeout=HANG_S,
        check=True,
    )
    result = json.loads(done.stdout.splitlines()[-1])
    statuses = {name: status for name, (status, _) in result["answers"].items()}
    assert statuses == {name: 201 if name == "submit a job" else 200 for name in statuses}, statuses
    return {"predict": result["answers"]["predict"][1], "imported": {name.split(".")[0] for name in result["modules"]}}


@pytest.mark.trains
def test_an_api_process_serves_and_predicts_without_torch_pybullet_or_the_view(tmp_path):
    """A GRU and the hand selector trained (in this process, by a job worker), then an API
    process answers the lab's mix, predict included, with what it imports: none of
    PRIMARY_ONLY, and the same plan as the primary makes (itself: no primary answers)."""
    from tests.api.factories import prediction_body
    from tests.api.test_jobs import wait_for

    settings = Settings(data_dir=tmp_path / "data", view=False, workers=1, example=True)
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        for params in ({"model": "svm"}, {"model": "gru", "arm": "both", "rows": 600, "epochs": 2}):
            job = client.post("/api/jobs", json={"kind": "train", "params": params}).json()
            assert wait_for(client, job["id"])["status"] == "succeeded"
        primary_plan = client.post("/api/predict", json=prediction_body()).json()
    answered = run_as_api_process(settings, prediction_body(), "http://127.0.0.1:9")  # nothing listens there
    assert answered["predict"] == primary_plan  # served on numpy and numba, the same plan
    assert answered["imported"].isdisjoint(PRIMARY_ONLY), sorted(answered["imported"] & set(PRIMARY_ONLY))


@pytest.mark.trains
def test_an_api_process_has_the_primary_answer_a_predict_that_needs_torch(tmp_path):
    """An LSTM serves (its generation runs on torch): the API process hands that predict to the
    primary, answers the rest itself, and still imports none of PRIMARY_ONLY."""
    from tests.api.factories import prediction_body
    from tests.api.test_jobs import wait_for

    primary = LiveServer(tmp_path / "data", view=False, workers=1, example=True).start()
    try:
        with httpx.Client(base_url=primary.url, timeout=HANG_S) as api:
            for params in ({"model": "svm"}, {"model": "lstm", "arm": "both", "rows": 300, "epochs": 1}):
                job = api.post("/api/jobs", json={"kind": "train", "params": params}).json()
                assert wait_for(api, job["id"])["status"] == "succeeded"
            primary_plan = api.post("/api/predict", json=prediction_body()).json()
        assert primary_plan["generator_name"].startswith("lstm")
        answered = run_as_api_process(primary.settings, prediction_body(), primary.url)
    finally:
        primary.stop()
    assert answered["predict"] == primary_plan
    assert answered["imported"].isdisjoint(PRIMARY_ONLY), sorted(answered["imported"] & set(PRIMARY_ONLY))


def test_an_api_process_sends_a_read_that_needs_the_primary_on_but_never_a_write(tmp_path, monkeypatch):
    """A route that reaches a primary-only library in an API process: a read goes to the primary
    (none answers at this address: the relay's 503 says so), a write is a 503 naming what it
    needed, not repeated there (it may have committed before it got that far) and changing nothing."""
    from server.primary_only import NeedsPrimary

    def needs_torch(*args, **kwargs):
        raise NeedsPrimary("this needs torch, which only the primary process holds", name="torch")

    settings = Settings(data_dir=tmp_path / "data", view=False, workers=0)
    app = create_app(settings, primary=Primary("http://127.0.0.1:9", None))  # nothing listens on port 9
    with TestClient(app, base_url="http://127.0.0.1") as api:
        target = api.post("/api/targets", json={"arm": "left", "joints": [1.0, 0.2, -1.0, -0.5, 0.0]}).json()
        monkeypatch.setattr("server.api.targets.targets.create_target", needs_torch)
        refused = api.post("/api/targets", json={"arm": "left", "joints": [1.0, 0.2, -1.0, -0.5, 0.0]})
        assert (refused.status_code, refused.json()["code"]) == (503, "needs_primary")
        assert refused.json()["detail"] == (
            "POST /api/targets: this needs torch, which only the primary process holds, "
            "and a write is not repeated there"
        )
        monkeypatch.setattr("server.api.targets.target_public", needs_torch)
        sent_on = api.get(f"/api/targets/{target['id']}")
        assert sent_on.status_code == 503 and sent_on.json()["detail"].startswith("the primary process does not answer")
        monkeypatch.undo()
        assert api.get("/api/targets").json()["count"] == 1


def test_an_api_process_keeps_the_primarys_libraries_out():
    """Once kept out, importing one raises NeedsPrimary (an ImportError: a library that only tries
    it takes it as absent); other imports and those made before are untouched."""
    script = """
import sys
from server.primary_only import NeedsPrimary, PRIMARY_ONLY, keep_primary_only_out
import yourdfpy
keep_primary_only_out()
import yourdfpy, json, sqlite3  # already imported, or not primary-only: as ever
refused = []
for name in ("torch", "matplotlib.pyplot", "pybullet", "viser"):
    try:
        __import__(name)
    except NeedsPrimary as error:
        refused.append((name, str(error), isinstance(error, ImportError)))
print(refused, sorted(set(PRIMARY_ONLY) & set(sys.modules) - {"yourdfpy", "trimesh"}))
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=HANG_S, check=True)
    assert (
        done.stdout.strip()
        == str(
            [
                ("torch", "this needs torch, which only the primary process holds", True),
                ("matplotlib.pyplot", "this needs matplotlib, which only the primary process holds", True),
                ("pybullet", "this needs pybullet, which only the primary process holds", True),
                ("viser", "this needs viser, which only the primary process holds", True),
            ]
        )
        + " []"
    )
