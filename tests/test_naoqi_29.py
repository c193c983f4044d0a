"""NAOqi 2.9 robots: TLS on tcps:// with a self-signed certificate and a user/password login.

Against the virtual Pepper in its 2.9 mode, over real libqi and real TLS: the bridge's
connection, the command-line bridge (the password from the environment or the prompt, never a
flag), a refused login, a certificate nobody vouches for, arms whose safety reflexes keep them
stiff, and the Robot page's link.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from server.bridge import Bridge, BridgeError, connect_robot
from server.robot.naoqi import ROBOT_PASSWORD_ENV, RobotLogin
from tests.live import NAOQI_29_LOGIN, LiveServer, virtual_pepper
from tests.waits import http

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live

WRONG = RobotLogin(NAOQI_29_LOGIN.user, "not-the-password")


@pytest.fixture(scope="module")
def robot29():
    with virtual_pepper(naoqi="2.9") as (url, _):
        yield url


@pytest.fixture
def server(tmp_path):
    live = LiveServer(tmp_path / "data", workers=0, view=False).start()
    yield live
    http.delete(f"{live.url}/api/link")
    live.stop()


def bridge_command(robot_url: str, server_url: str, tmp_path, *flags: str, password: str | None, stdin: str = ""):
    """``teachbench bridge`` as a user runs it; the password only in the environment, if at all."""
    env = {k: v for k, v in os.environ.items() if k != ROBOT_PASSWORD_ENV}
    if password is not None:
        env[ROBOT_PASSWORD_ENV] = password
    command = [sys.executable, "-m", "server.cli", "bridge", "--robot", robot_url, "--server", server_url]
    command += ["--outbox", str(tmp_path / "outbox"), *flags]
    return subprocess.run(command, env=env, input=stdin, capture_output=True, text=True, timeout=300)


def test_the_bridge_logs_in_over_tls_and_records_through_it(robot29, server, tmp_path):
    bridge = Bridge(connect_robot(robot29, login=NAOQI_29_LOGIN, insecure=True), server.url, None, tmp_path / "out")
    hand_session = connect_robot(robot29, login=NAOQI_29_LOGIN, insecure=True)
    try:
        facts = bridge.facts()
        assert facts.naoqi == "2.9.5.172" and facts.body_type == "juliette"
        bridge.set_compliant("left", True)
        bridge.start_recording("left")
        hand_session.service("VirtualPepperHand").guide("left", 20)
        stats = bridge.stop_recording()
        bridge.set_compliant("left", False)
        demo = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()
        assert demo["source"] == "robot" and demo["sample_count"] == stats.samples > 1
    finally:
        hand_session.close()
        bridge.close()


def test_a_wrong_password_is_refused_by_name_without_retrying(robot29):
    with pytest.raises(BridgeError, match="refused the login of user 'nao': a wrong user or password") as refused:
        connect_robot(robot29, login=WRONG, insecure=True)
    assert refused.value.code == "robot_login_refused"


def test_a_self_signed_certificate_is_accepted_only_when_asked(robot29):
    with pytest.raises(BridgeError, match="cannot check .*self-signed.*--insecure") as unchecked:
        connect_robot(robot29, login=NAOQI_29_LOGIN)
    assert unchecked.value.code == "robot_certificate_unchecked"
    with pytest.raises(BridgeError, match="needs a login"):
        connect_robot(robot29, insecure=True)


def test_the_command_line_bridge_takes_the_password_from_the_environment_or_the_prompt(robot29, server, tmp_path):
    flags = ("--user", "nao", "--insecure", "--capture")
    # No mark in view: the capture is refused, after the connection said what it reached.
    from_env = bridge_command(robot29, server.url, tmp_path, *flags, password=NAOQI_29_LOGIN.password)
    assert "connected to virtual-pepper: NAOqi 2.9.5.172 (TLS, certificate not checked (--insecure))" in from_env.stdout
    prompted = bridge_command(robot29, server.url, tmp_path, *flags, password=None, stdin=NAOQI_29_LOGIN.password)
    assert "password of nao" in prompted.stdout + prompted.stderr and "NAOqi 2.9.5.172" in prompted.stdout
    wrong = bridge_command(robot29, server.url, tmp_path, *flags, password=WRONG.password)
    assert wrong.returncode == 1 and "refused the login of user 'nao'" in wrong.stderr
    unchecked = bridge_command(robot29, server.url, tmp_path, "--user", "nao", password=NAOQI_29_LOGIN.password)
    assert unchecked.returncode == 1 and "pass --insecure" in unchecked.stderr
    help_text = subprocess.run([sys.executable, "-m", "server.cli", "bridge", "--help"], capture_output=True, text=True)
    assert "--user" in help_text.stdout and "--password" not in help_text.stdout


def test_arms_a_29_robot_keeps_stiff_are_said_so_before_a_recording_starts(server, tmp_path):
    with virtual_pepper("--refuse-compliance", naoqi="2.9") as (url, _):
        flags = ("--user", "nao", "--insecure", "--record", "1")
        stiff = bridge_command(url, server.url, tmp_path, *flags, password=NAOQI_29_LOGIN.password)
        assert stiff.returncode == 1 and "NAOqi 2.9.5.172" in stiff.stdout
        assert "safety reflexes keep it stiff" in stiff.stderr and "cannot be guided by hand" in stiff.stderr
        robot = connect_robot(url, login=NAOQI_29_LOGIN, insecure=True)
        assert robot.service("ALMotion").getStiffnesses("LArm") == [1.0] * 6  # stiffened again, not left half-way
        robot.close()
    assert http.get(f"{server.url}/api/demos").json()["count"] == 0  # no recording was started


def test_the_robot_page_link_logs_in_and_keeps_no_password(robot29, server):
    body = {"url": robot29, "user": "nao", "insecure": True}
    wrong = http.post(f"{server.url}/api/link", json={**body, "password": WRONG.password})
    assert wrong.status_code == 422 and "refused the login of user 'nao'" in wrong.json()["detail"]
    unchecked = http.post(f"{server.url}/api/link", json={**body, "insecure": False, "password": "x"})
    assert unchecked.status_code == 422 and "self-signed" in unchecked.json()["detail"]
    connected = http.post(f"{server.url}/api/link", json={**body, "password": NAOQI_29_LOGIN.password}).json()
    assert connected["connected"] and connected["facts"]["naoqi"] == "2.9.5.172" and connected["url"] == robot29
    assert NAOQI_29_LOGIN.password not in http.get(f"{server.url}/api/link").text
