"""Teaching a Pepper from the Robot page, in a real browser, against the virtual Pepper over libqi:
connect, record a demo in one tap, capture a target, predict and run (never without a confirm), stop."""

from __future__ import annotations

from playwright.sync_api import expect

from server.bridge import connect_robot
from server.robot.kinematics import rest_posture
from tests.e2e.browser import browser_page
from tests.live import NAOQI_29_LOGIN, LiveServer, free_port, train_served_models, virtual_pepper
from tests.waits import http, until


def test_connect_record_capture_predict_run_and_stop_from_the_robot_page(robot_url, tmp_path):
    server = LiveServer(tmp_path / "data", example=True, workers=1, viser_port=free_port()).start()
    session = connect_robot(robot_url)
    motion, hand = session.service("ALMotion"), session.service("VirtualPepperHand")
    try:
        train_served_models(server.url)
        demos_before = http.get(f"{server.url}/api/demos").json()["count"]
        hand.placeCube(20)
        hand.turnHead(0.137, 0.397)
        with browser_page() as page:
            answers: list[bool] = []  # what the user answers each confirm, in turn
            page.on("dialog", lambda dialog: dialog.accept() if answers.pop(0) else dialog.dismiss())
            errors: list[str] = []
            page.on("pageerror", lambda error: errors.append(str(error)))
            page.goto(f"{server.url}/#/robot")
            expect(page.locator("#sight")).to_be_hidden()  # no broken image before a picture
            expect(page.locator("#record")).to_be_disabled()
            assert page.locator("#record").get_attribute("title") == "connect to a robot first"
            connect_on_the_page(page, robot_url, "virtual-pepper")
            expect(page.locator("#robot-facts")).to_contain_text("2.5.10.7")
            expect(page.locator("#sight-text")).to_contain_text("mark at")  # the live picture
            expect(page.locator("#sight")).to_be_visible()
            expect(page.locator("#joint-plot polyline")).to_have_count(5)  # the arm's joints, from the first states
            page.fill("#teach-tags", "session-1, ada")
            page.click("#set-teaching")
            expect(page.locator("#record-msg")).to_contain_text("tags session-1, ada")

            answers.append(True)  # "hold the arm": yes
            page.click("#compliant")
            expect(page.locator("#record-msg")).to_contain_text("is compliant")
            page.click("#record")
            expect(page.locator("#record")).to_contain_text("Stop (")
            hand.guide("left", 20)
            page.click("#record")
            expect(page.locator("#last-demo")).to_contain_text("samples")
            demo_id = int(page.locator("#last-demo a").inner_text().split()[-1])
            expect(page.locator("#unfinished")).to_be_hidden()  # the finished recording is not offered
            demo = http.get(f"{server.url}/api/demos/{demo_id}").json()
            assert demo["source"] == "robot" and {"session-1", "ada"} <= set(demo["tags"])
            assert http.get(f"{server.url}/api/demos").json()["count"] == demos_before + 1
            page.click("#stiff")

            answers.append(True)  # the example data taught this grasp: "make a second target anyway?"
            page.click("#capture")
            expect(page.locator("#capture-msg")).to_contain_text("captured")
            hand.turnHead(0.25, 0.3)
            page.click("#add-view")
            expect(page.locator("#capture-msg")).to_contain_text("view")

            page.click("#predict")
            expect(page.locator("#plan-msg")).to_contain_text("the safety filter accepts it")
            plan = http.get(f"{server.url}/api/link").json()["plan"]
            expect(page.locator("#plan-msg")).to_contain_text(f"by mdc #{plan['generator_id']} (left)")
            expect(page.locator("#plan-msg")).to_contain_text("(planned with calibration ")
            expect(page.locator("#plan-msg")).to_contain_text(f"chosen by svm #{plan['selector_id']}")
            # A newer generator serves before the plan is run: the page refuses it and offers to predict again.
            params = {"model": "mdc", "arm": "left", "rows": 200, "synthesise": 0.0}
            job = http.post(f"{server.url}/api/jobs", json={"kind": "train", "params": params}).json()
            until(lambda: http.get(f"{server.url}/api/jobs/{job['id']}").json()["status"] == "succeeded", "training")
            answers.append(True)  # "run on the robot?": yes, but it is stale
            page.click("#run")
            expect(page.locator("#plan-msg")).to_contain_text("is stale")
            expect(page.locator("#predict-again")).to_be_visible()
            expect(page.locator("#run")).to_be_disabled()
            page.click("#predict-again")
            newer = http.get(f"{server.url}/api/models", params={"kind": "mdc", "arm": "left"}).json()["data"][0]
            expect(page.locator("#plan-msg")).to_contain_text(f"by mdc #{newer['id']} (left)")
            before = motion.getAngles("LArm", True)
            answers.append(False)  # "run on the robot?": no
            page.click("#run")
            expect(page.locator("#run")).to_be_enabled()
            assert not http.get(f"{server.url}/api/link").json()["motion"] and motion.getAngles("LArm", True) == before
            hand.holdArm("left", True)  # the motion lasts until the stop, however slow this machine is
            answers.append(True)
            page.click("#run")
            expect(page.locator("#robot-stop")).to_be_visible()  # reachable from every page
            page.goto(f"{server.url}/#/demos")
            page.click("#robot-stop")
            expect(page.locator("#robot-stop")).to_be_hidden()
            run = until(lambda: http.get(f"{server.url}/api/link").json()["last_run"], "the trial")
            assert run["outcome"] == "stopped" and motion.getTaskList() == []
            assert run["run"]["seen_before"] == [plan["observation"][k] for k in ("cx", "cy", "head_pitch", "head_yaw")]
            assert run["run"]["condition"]["reflexes"]["fall_manager"] is True
            assert http.get(f"{server.url}/api/robot-runs").json()["count"] == 1
            hand.holdArm("left", False)

            # The run stopped short: the teacher corrects it by hand, and it becomes a demo of the run.
            page.goto(f"{server.url}/#/robot")
            expect(page.locator("#robot-facts .reflexes")).to_contain_text("collision protection L on")
            expect(page.locator("#robot-facts .temperatures")).to_contain_text("°C")
            expect(page.locator("#correct")).to_be_visible()
            answers.append(True)  # "hold the arm": yes
            page.click("#correct")
            expect(page.locator("#record-msg")).to_contain_text(f"recording the correction of trial {run['run']['id']}")
            hand.guide("left", 20)
            page.click("#record")
            expect(page.locator("#record-msg")).to_contain_text("stored")
            (trial,) = http.get(f"{server.url}/api/robot-runs").json()["data"]
            expect(page.locator("#last-demo")).to_contain_text(f"demo {trial['correction_demo_id']}")
            correction = http.get(f"{server.url}/api/demos/{trial['correction_demo_id']}").json()
            assert "correction" in correction["tags"] and correction["robot_condition"]["stiffness"]["LArm"] == 0.0
            targets = http.get(f"{server.url}/api/targets", params={"limit": 1000}).json()["data"]
            made = [t for t in targets if t["notes"].endswith(f"correcting robot run {trial['id']}")]
            assert len(made) == 1 and f"its end is target {made[0]['id']}" in correction["notes"]
            page.click("#stiff")

            # A motor too hot: the run is refused before anything moves, and the page says why.
            hand.setTemperature("LShoulderPitch", 68.0)
            page.click("#predict")
            expect(page.locator("#plan-msg")).to_contain_text("the safety filter accepts it")
            answers.append(True)
            page.click("#run")
            expect(page.locator("#plan-msg")).to_contain_text("LShoulderPitch is at 68 °C")
            assert http.get(f"{server.url}/api/robot-runs").json()["count"] == 1
            assert errors == []
    finally:
        hand.setTemperature("LShoulderPitch", 34.0)
        http.delete(f"{server.url}/api/link")
        session.close()
        server.stop()


def connect_on_the_page(page, robot_url: str, facts: str) -> None:
    """Connect the open Robot page to ``robot_url`` and wait for the robot's facts to say ``facts``."""
    page.fill("#robot-url", robot_url)
    page.click("#connect")
    expect(page.locator("#robot-facts")).to_contain_text(facts)


def record_on_the_page(page, server_url: str, robot_url: str) -> None:
    """Open the Robot page, connect, make the left arm compliant and start recording it."""
    page.goto(f"{server_url}/#/robot")
    connect_on_the_page(page, robot_url, "virtual-pepper")
    page.click("#compliant")
    expect(page.locator("#record-msg")).to_contain_text("is compliant")
    page.click("#record")
    expect(page.locator("#record")).to_contain_text("Stop (")


def test_a_disconnect_mid_recording_keeps_the_demo_and_stiff_arms_are_said_so_on_the_page(robot_url, tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, viser_port=free_port()).start()
    session = connect_robot(robot_url)
    hand = session.service("VirtualPepperHand")
    try:
        with browser_page() as page, virtual_pepper("--refuse-compliance") as (stiff_url, _):
            page.on("dialog", lambda dialog: dialog.accept())
            errors: list[str] = []
            page.on("pageerror", lambda error: errors.append(str(error)))
            record_on_the_page(page, server.url, robot_url)
            hand.guide("left", 20)
            page.click("#disconnect")  # before Stop
            expect(page.locator("#record-msg")).to_contain_text("the recording ended")
            expect(page.locator("#record")).to_be_disabled()
            try:
                expect(page.locator("#last-demo")).to_contain_text("disconnected while recording")
            except AssertionError as error:  # seen twice under CI load: say what the server knew
                link = http.get(f"{server.url}/api/link").json()
                demos = http.get(f"{server.url}/api/demos").json()["data"]
                raise AssertionError(f"{error}\nlink status: {link}\ndemos: {demos}") from None
            demo_id = int(page.locator("#last-demo a").inner_text().split()[-1])
            demo = http.get(f"{server.url}/api/demos/{demo_id}").json()
            last = http.get(f"{server.url}/api/link").json()["last_demo"]
            assert "interrupted" in demo["tags"] and demo["timing"]["arrived"] == last["samples"]
            assert last["samples"] + last["gaps"] > 100  # a busy machine's missed ticks are counted gaps

            connect_on_the_page(page, stiff_url, "stiff")
            page.click("#compliant")
            expect(page.locator("#record-msg")).to_contain_text("stays at stiffness 0.60")
            page.click("#record")
            expect(page.locator("#record-msg")).to_contain_text("make it compliant first")
            assert http.get(f"{server.url}/api/demos").json()["count"] == 1
            assert errors == []
    finally:
        http.delete(f"{server.url}/api/link")
        session.close()
        server.stop()


def test_a_recording_the_link_could_not_finish_is_said_so_on_the_page(robot_url, tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    hand = (session := connect_robot(robot_url)).service("VirtualPepperHand")
    try:
        with browser_page() as page:
            page.on("dialog", lambda dialog: dialog.accept())
            record_on_the_page(page, server.url, robot_url)
            recording = http.get(f"{server.url}/api/link").json()["recording"]["recording_id"]
            hand.guide("left", 20)
            http.post(f"{server.url}/api/recordings/{recording}/discard").raise_for_status()  # another client
            page.click("#disconnect")  # the link then cannot finish it into a demo
            expect(page.locator("#last-demo")).to_contain_text("could not be finished")
            expect(page.locator("#last-demo")).to_contain_text(f"recording {recording} is discarded")
            assert http.get(f"{server.url}/api/demos").json()["count"] == 0
    finally:
        http.delete(f"{server.url}/api/link")
        session.close()
        server.stop()


def test_a_recording_left_unfinished_is_finished_or_discarded_from_the_robot_page(tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    try:
        left = []  # what a bridge that ended before finishing leaves on the server
        for samples in (60, 30):
            made = http.post(f"{server.url}/api/recordings", json={"arm": "left", "rate_hz": 50, "source": "robot"})
            chunk = {"seq": 0, "samples": [rest_posture("left").tolist()] * samples}
            http.post(f"{server.url}/api/recordings/{made.json()['id']}/samples", json=chunk).raise_for_status()
            left.append(made.json()["id"])
        with browser_page() as page:
            page.on("dialog", lambda dialog: dialog.accept())
            page.goto(f"{server.url}/#/robot")
            expect(page.locator("#unfinished-list li")).to_have_count(2)
            first = f"recording {left[0]}: left arm, 60 samples (1.2 s"
            expect(page.locator("#unfinished-list")).to_contain_text(first)
            page.click(f"[data-finish='{left[0]}']")
            expect(page.locator("#unfinished-msg")).to_contain_text(f"recording {left[0]} is demo")
            demo_id = int(page.locator("#unfinished-msg a").inner_text().split()[-1])
            page.click(f"[data-discard='{left[1]}']")
            expect(page.locator("#unfinished-msg")).to_contain_text(f"recording {left[1]} discarded")
            expect(page.locator("#unfinished")).to_be_hidden()
        demo = http.get(f"{server.url}/api/demos/{demo_id}").json()
        assert demo["sample_count"] == 60 and demo["source"] == "robot"
        assert http.get(f"{server.url}/api/recordings/{left[1]}").json()["status"] == "discarded"
        assert http.get(f"{server.url}/api/demos").json()["count"] == 1
    finally:
        server.stop()


def test_a_naoqi_29_robot_is_reached_with_a_login_from_the_robot_page(tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    try:
        with virtual_pepper(naoqi="2.9") as (url, _), browser_page() as page:
            page.goto(f"{server.url}/#/robot")
            expect(page.locator("#login")).to_be_hidden()  # NAOqi 2.5's tcp:// has no login
            page.fill("#robot-url", url)
            expect(page.locator("#login")).to_be_visible()
            page.fill("#robot-user", NAOQI_29_LOGIN.user)
            page.fill("#robot-password", NAOQI_29_LOGIN.password)
            page.click("#connect")
            expect(page.locator("#link-msg")).to_contain_text("self-signed")  # not accepted unasked
            page.check("#robot-insecure")
            page.fill("#robot-password", "not-the-password")
            page.click("#connect")
            expect(page.locator("#link-msg")).to_contain_text("refused the login of user 'nao'")
            page.fill("#robot-password", NAOQI_29_LOGIN.password)
            page.click("#connect")
            expect(page.locator("#link-msg")).to_contain_text("connected to virtual-pepper, NAOqi 2.9.5.172")
            expect(page.locator("#robot-facts")).to_contain_text("2.9.5.172")
            expect(page.locator("#robot-password")).to_have_value("")  # not left in the page
            assert NAOQI_29_LOGIN.password not in page.evaluate("JSON.stringify(localStorage)")
            http.delete(f"{server.url}/api/link")
    finally:
        server.stop()
