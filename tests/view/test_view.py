import numpy as np
import pytest
import viser

from server.core.roles import local_principal
from server.robot.kinematics import arm_limits
from server.view.actions import demo_shown, rehearsed, save_recording
from server.view.view import TeachView
from tests.api.conftest import make_client
from tests.api.factories import prediction_body
from tests.api.test_jobs import wait_for
from tests.live import free_port
from tests.view.motion import arm_like, motion_shape

# Trains models (its module's fixture): make test-fast leaves it out.
pytestmark = pytest.mark.trains

LOCAL = local_principal(writes_need_token=False)  # a server without accounts: its one user


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A server with the example data, a view, and small trained models (module-wide)."""
    port = free_port()
    tmp = tmp_path_factory.mktemp("view")
    with make_client(tmp, workers=1, example=True, view=True, viser_port=port) as client:
        jobs = [
            client.post(
                "/api/jobs", json={"kind": "train", "params": {"rows": 600, "epochs": 1, "input_mode": "bench"}}
            ).json(),
            client.post("/api/jobs", json={"kind": "train", "params": {"model": "svm"}}).json(),
            client.post("/api/jobs", json={"kind": "augment", "params": {"rows": 120, "arm": "left"}}).json(),
        ]
        for job in jobs:
            assert wait_for(client, job["id"])["status"] == "succeeded"
        yield client, port


def test_show_every_kind(trained):
    client, _ = trained
    demo = client.get("/api/demos", params={"arm": "left", "limit": 3}).json()["data"]
    shown = client.post("/api/view/show", json={"what": "demo", "id": demo[0]["id"]}).json()
    assert shown["tracks"][0]["samples"] == demo[0]["sample_count"] and shown["rate_hz"] == 50
    template = client.post("/api/templates", json={"demo_ids": [d["id"] for d in demo]}).json()
    shown = client.post("/api/view/show", json={"what": "template", "id": template["id"]}).json()
    assert len(shown["tracks"]) == 4
    (dataset,) = client.get("/api/datasets").json()
    assert (
        len(
            client.post("/api/view/show", json={"what": "dataset", "id": dataset["id"], "rows": [0, 5]}).json()[
                "tracks"
            ]
        )
        == 2
    )
    gru = client.get("/api/models", params={"kind": "gru", "arm": "right"}).json()["data"][0]
    shown = client.post("/api/view/show", json={"what": "model", "id": gru["id"], "count": 20}).json()
    assert len(shown["tracks"]) == 20
    named = int(shown["title"].rsplit("held-out target ", 1)[1])  # the Targets page's id, not an index in the arm
    taught = client.get(f"/api/targets/{named}").json()
    assert taught["arm"] == "right"
    np.testing.assert_allclose(client.app.state.view.shown.taught["right"], taught["joints"], atol=1e-6)
    prediction = prediction_body()
    shown = client.post("/api/view/show", json={"what": "prediction", "prediction": prediction}).json()
    assert shown["tracks"][0]["arm"] == "left"
    assert client.post("/api/view/show", json={"what": "demo", "id": 9999}).status_code == 404
    assert (
        client.post("/api/view/show", json={"what": "dataset", "id": dataset["id"], "rows": [10**6]}).status_code == 422
    )
    regions = client.post("/api/view/regions").json()
    assert regions["visible_points"] > 0 and regions["left"] > 0 and regions["right"] > 0


@pytest.fixture
def stepped_view():
    """A view of its own whose time moves only when the test steps it."""
    view = TeachView(viser.ViserServer(port=free_port(), verbose=False), run_clock=False)
    yield view
    view.server.stop()


STEPS = [k / 64 for k in range(65)]  # 1 s in steps exact in binary floating point


def test_the_view_replays_at_the_trajectorys_rate(trained, stepped_view):
    client, _ = trained
    demo = client.get("/api/demos", params={"limit": 1}).json()["data"][0]
    with client.app.state.sessions() as session:
        stepped_view.show(demo_shown(session, demo["id"]))
    stepped_view.set_playing(True)
    assert stepped_view.gui_play.value  # the panel shows what plays
    for now in STEPS:
        stepped_view.step(now)
    assert stepped_view.playback.time_s == 1.0 and stepped_view.playback.index == 50  # 1 s at 50 Hz
    np.testing.assert_array_equal(stepped_view.arm_posture("left"), np.array(demo_samples(client, demo))[50])


def demo_samples(client, demo) -> list:
    return client.get(f"/api/demos/{demo['id']}").json()["samples"]


def test_recording_in_the_view_lands_as_a_demo_at_50_hz(trained, stepped_view):
    client, _ = trained
    view = stepped_view
    view.start_recording("left", "tab 1", LOCAL)
    start = view.arm_posture("left")
    for k, now in enumerate(STEPS[:64]):  # offset so that no step falls on a 20 ms tick
        view.set_arm("left", start + 0.001 * k)
        view.step(0.003 + now)  # 0.003 … 0.987 s: ticks at 0.003 + 0.02 m, m = 0 … 49
    samples = np.array(view.stop_recording("tab 1").samples)
    assert len(samples) == 50
    with client.app.state.sessions() as session:
        demo_id = save_recording(session, "left", samples, 50.0, LOCAL)
    demo = client.get(f"/api/demos/{demo_id}").json()
    assert demo["source"] == "sim" and demo["rate_hz"] == 50 and demo["sample_count"] == len(samples)


def test_a_practice_recording_in_the_view_is_replayed_and_stored_nowhere(stepped_view):
    """Practice (issue: a lab of people): what was rehearsed is shown, nothing is kept."""
    view = stepped_view
    view.start_recording("left", "tab 1", LOCAL)
    start = view.arm_posture("left")
    for k, now in enumerate(STEPS[:64]):
        view.set_arm("left", start + 0.001 * k)
        view.step(0.003 + now)
    said = rehearsed(view, view.stop_recording("tab 1"))
    assert said == "practice: 50 samples over 1.0 s, replayed here; nothing stored"
    assert view.shown is not None and view.shown.title == "practice (left arm, not stored)"


def test_the_show_dropdowns_are_fed_from_the_database(trained):
    from server.view.actions import item_labels

    client, _ = trained
    with client.app.state.sessions() as session:
        demos = item_labels(session, "demo")
        models = item_labels(session, "model")
    assert len(demos) >= 96  # the example demos (and any recorded by other tests)
    assert demos[0].startswith("#") and all(" gru " in m for m in models)


def test_the_view_listens_on_loopback_unless_told_otherwise(tmp_path):
    from server.config import Settings

    assert Settings(data_dir=tmp_path, host="0.0.0.0").viser_host == "127.0.0.1"
    with make_client(tmp_path, workers=0, view=True, viser_port=free_port(), host="0.0.0.0") as client:
        assert client.app.state.view.server.get_host() == "127.0.0.1"


def test_the_bench_map_and_teach_here_next_in_the_view(trained):
    client, _ = trained
    assert client.post("/api/view/bench-map", json={"arm": "left"}).status_code == 409  # not evaluated yet
    gru = client.get("/api/models", params={"kind": "gru", "arm": "left"}).json()["data"][0]
    evaluate = client.post(
        "/api/jobs", json={"kind": "evaluate", "params": {"model_ids": [gru["id"]], "closed_loop": False}}
    ).json()
    assert wait_for(client, evaluate["id"])["status"] == "succeeded"
    shown = client.post("/api/view/bench-map", json={"arm": "left"}).json()
    assert f"model {gru['id']} (left)" in shown["message"]
    nodes = client.app.state.view.server.scene._handle_from_node_name
    bench_map = client.get(f"/api/models/{gru['id']}/bench-map").json()
    assert len(nodes["/bench_map/left"].points) == len(bench_map["xy"])
    assert {f"/bench_map/left/teach_next/{i}" for i in range(3)} <= set(nodes)
    client.app.state.view.clear_overlays()  # the panel's "Clear overlays"
    assert not any(name.startswith(("/bench_map", "/regions")) for name in nodes)
    client.post("/api/view/bench-map", json={"arm": "left"})
    (first,) = client.get(f"/api/models/{gru['id']}/teach-next").json()["data"]
    assert client.post("/api/view/cube", json={"x": first["x"], "y": first["y"]}).json() == {
        "x": first["x"],
        "y": first["y"],
    }
    assert client.app.state.view.cube_xy.tolist() == [first["x"], first["y"]]
    refused = client.post("/api/view/cube", json={"x": 2.0, "y": 0.0})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["body", "x"]  # off the bench
    assert client.app.state.view.cube_xy.tolist() == [first["x"], first["y"]]  # unchanged


def test_without_loop_the_replay_stops_at_its_end_and_play_unticks(trained, stepped_view):
    client, _ = trained
    demo = client.get("/api/demos", params={"limit": 1}).json()["data"][0]
    with client.app.state.sessions() as session:
        stepped_view.show(demo_shown(session, demo["id"]))
    stepped_view.gui_loop.value = False
    stepped_view.gui_play.value = True  # as a click on Play does
    assert stepped_view.playback.playing
    duration = stepped_view.playback.duration_s
    for now in (0.0, duration / 2, duration + 1.0):
        stepped_view.step(now)
    assert not stepped_view.playback.playing and not stepped_view.gui_play.value
    stepped_view.set_playing(True)
    stepped_view.gui_joints["LShoulderPitch"].value = 0.3  # the user moves a joint: the replay yields
    assert not stepped_view.playback.playing and not stepped_view.gui_play.value


def test_capture_target_needs_the_hand_on_the_mark_and_stores_the_head_the_sliders_show(trained, stepped_view):
    from server.domain.errors import Conflict, Invalid
    from server.robot import workbench as wb
    from server.view.actions import capture_target, hand_to_cube

    client, _ = trained
    state = client.app.state
    view = stepped_view
    view.cube_xy = wb.PLACEMENTS[8].copy()  # the left arm's side
    demo = client.get("/api/demos", params={"limit": 1}).json()["data"][0]
    with state.sessions() as session:
        view.show(demo_shown(session, demo["id"]))
    view.set_playing(True)
    targets_before = client.get("/api/targets").json()["count"]
    with state.sessions() as session, pytest.raises(Invalid, match="mm from the mark"):
        capture_target(view, session, state.artifacts, state.scene, "left", LOCAL)  # the arm at rest
    assert not view.playback.playing and client.get("/api/targets").json()["count"] == targets_before

    assert hand_to_cube(view, "left") < 0.001
    view.gui_joints["HeadPitch"].value = 0.4
    view.gui_joints["HeadYaw"].value = 0.3
    # The example data teaches this placement already: a second target here asks first.
    with state.sessions() as session, pytest.raises(Conflict, match=r"target \d+ of the left arm already grasps here"):
        capture_target(view, session, state.artifacts, state.scene, "left", LOCAL)
    assert client.get("/api/targets").json()["count"] == targets_before
    with state.sessions() as session:
        target_id = capture_target(view, session, state.artifacts, state.scene, "left", LOCAL, allow_duplicate=True)
    target = client.get(f"/api/targets/{target_id}").json()
    (observation,) = target["observations"]
    assert (observation["head_pitch"], observation["head_yaw"]) == (0.4, 0.3)
    np.testing.assert_allclose(target["joints"], view.arm_posture("left"))


def test_dragging_the_hand_records_a_smooth_motion_with_its_holds_trimmed(trained, stepped_view):
    from server.learning.safety import speed_limits

    client, _ = trained
    view = stepped_view
    rest = view.arm_posture("left")
    far = rest + np.array([-0.6, 0.3, 0.0, -0.4, 0.2])
    view.start_recording("left", "tab 1", LOCAL)
    ticks = [k / 50 for k in range(251)]  # 5 s of the 50 Hz clock
    for now in ticks:
        if now == 1.0:
            view.move_arm_towards("left", far)  # a gizmo update far away: one jump of the IK target
        view.step(now + 0.001)
    samples = np.array(view.stop_recording("tab 1").samples)
    speeds = np.abs(np.diff(samples, axis=0)) * 50
    assert np.all(speeds <= speed_limits("left") * (1 + 1e-9))  # no spike: at most the safe speed
    assert arm_like(motion_shape("left", samples)), motion_shape("left", samples)
    np.testing.assert_array_equal(samples[-1], np.clip(far, *arm_limits("left")))  # there, exactly
    with client.app.state.sessions() as session:
        demo_id = save_recording(session, "left", samples, 50.0, LOCAL)
    demo = client.get(f"/api/demos/{demo_id}").json()
    assert "too-fast" not in demo["tags"]
    # 1 s of stillness before the drag and ~2 s after it: 0.2 s of each kept
    assert demo["sample_count"] < len(samples) - 100
    kept = np.array(demo_samples(client, demo))
    assert np.ptp(kept[:5], axis=0).max() < 1e-9 and np.ptp(kept[-5:], axis=0).max() < 1e-9


def test_a_jump_in_a_recording_is_kept_but_tagged_too_fast(trained):
    client, _ = trained
    samples = np.tile(np.array([1.5, 0.15, -1.2, -0.5, 0.0]), (100, 1))
    samples[50:] += np.array([0.0, 0.3, 0.0, 0.4, 0.0])  # two joints jumped in one tick
    with client.app.state.sessions() as session:
        demo_id = save_recording(session, "left", samples, 50.0, LOCAL)
    demo = client.get(f"/api/demos/{demo_id}").json()
    assert "too-fast" in demo["tags"] and "LShoulderRoll" in demo["notes"] and "LElbowRoll" in demo["notes"]


def test_a_stalled_clock_or_a_dragged_slider_never_makes_a_jump_in_a_recording(stepped_view):
    from types import SimpleNamespace

    view = stepped_view
    rest = view.arm_posture("left")
    view.start_recording("left", "tab 1", LOCAL)
    view.move_arm_towards("left", rest + np.array([-0.6, 0.3, 0.0, -0.4, 0.2]))
    # 50 Hz, but the machine stalls for half a second twice; then a slider is dragged far.
    ticks = [k / 50 for k in range(50)] + [1.5 + k / 50 for k in range(50)] + [3.0 + k / 50 for k in range(150)]
    for now in ticks:
        if now == 3.0:
            view.gui_joints["LElbowYaw"]._impl.value = float(rest[2] + 1.0)
            view._slider_moved("LElbowYaw", SimpleNamespace(client_id=None, client=None))
        view.step(now + 0.001)
    samples = np.array(view.stop_recording("tab 1").samples)
    assert arm_like(motion_shape("left", samples)), motion_shape("left", samples)
    assert samples[-1][2] == pytest.approx(rest[2] + 1.0)  # the slider's value was reached, smoothly


def test_the_twin_follows_the_robots_joints_except_while_a_plan_plays(stepped_view):
    from server.robot.kinematics import arm_joint_names, rest_posture
    from server.view.shown import Shown, Track

    left = dict(zip(arm_joint_names("left"), [0.5, 0.3, -1.0, -0.8, 0.1], strict=True))
    robot = {"HeadPitch": 0.3, "HeadYaw": -0.2, **left}
    stepped_view.follow({**robot, "LHand": 0.6, "HipRoll": 0.0})  # names the view has no joint for are left out
    np.testing.assert_allclose(stepped_view.arm_posture("left"), [0.5, 0.3, -1.0, -0.8, 0.1])
    assert stepped_view.head == (0.3, -0.2)
    plan = np.linspace(rest_posture("left"), rest_posture("left") + 0.2, 25)
    stepped_view.gui_loop.value = False
    stepped_view.show(Shown("plan", 25.0, [Track("left", plan, "plan")]))
    stepped_view.set_playing(True)
    stepped_view.follow({**robot, "HeadYaw": 0.4})
    assert stepped_view.head == (0.3, -0.2)  # the preview plays on
    np.testing.assert_array_equal(stepped_view.arm_posture("left"), plan[0])
    for now in STEPS:
        stepped_view.step(now)  # 1 s: the 25-sample plan has ended
    stepped_view.follow({**robot, "HeadYaw": 0.4})
    assert stepped_view.head == (0.3, 0.4)
    np.testing.assert_allclose(stepped_view.arm_posture("left"), [0.5, 0.3, -1.0, -0.8, 0.1])
    stepped_view.gui_loop.value = True  # a looping preview plays until it is paused (the plan is run)
    stepped_view.show(Shown("plan", 25.0, [Track("left", plan, "plan")]))
    stepped_view.set_playing(True)
    for now in STEPS:
        stepped_view.step(2 + now)
    stepped_view.follow(robot)
    assert stepped_view.head == (0.3, 0.4)
    stepped_view.set_playing(False)
    stepped_view.follow(robot)
    assert stepped_view.head == (0.3, -0.2)


def test_a_frame_update_moves_the_robots_joints_as_viser_s_full_update_does(stepped_view):
    """The view resends only the joints that moved: after arms and head have moved, every joint
    frame shows what viser's own update (all joints recomputed) gives for that configuration."""
    from viser.extras import ViserUrdf

    rng = np.random.default_rng(3)
    for arm in ("left", "right", "left"):
        lower, upper = arm_limits(arm)
        stepped_view.set_arm(arm, rng.uniform(lower, upper))
        stepped_view.set_head(float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.5, 0.5)))
    robot = stepped_view.robot
    shown = [(np.array(f.wxyz), np.array(f.position)) for f in robot._joint_frames]
    ViserUrdf.update_cfg(robot, np.array([stepped_view.posture[n] for n in stepped_view.joint_names]))
    assert len(shown) == 22
    for (wxyz, position), frame in zip(shown, robot._joint_frames, strict=True):
        same_turn = min(np.abs(wxyz - frame.wxyz).max(), np.abs(wxyz + frame.wxyz).max())  # q and −q: one rotation
        assert same_turn < 1e-9 and np.abs(position - frame.position).max() < 1e-12


def test_a_staircase_of_goals_records_the_smooth_motion_of_an_arm(stepped_view):
    """What the browser sends while a teacher drags: a slider's small steps with pauses between
    them, a gizmo's few updates a second at uneven times. The arm moves through each as an arm
    does; at rest it holds still, sample for sample."""
    view = stepped_view
    rng = np.random.default_rng(7)
    goal = view.arm_posture("left")
    view.start_recording("left", "tab 1", LOCAL)
    updates = np.cumsum(rng.uniform(0.05, 0.35, 30))  # 30 updates over ~6 s, 3 to 20 a second
    ticks = [k / 50 for k in range(int(updates[-1] * 50) + 150)]  # then 3 s at rest
    pending = list(updates)
    for now in ticks:
        while pending and pending[0] <= now:
            pending.pop(0)
            goal = goal + rng.choice([0.02, 0.05]) * np.array([-1.0, 0.5, 0.0, -0.5, 0.3])
            view.move_arm_towards("left", goal, "tab 1")
        view.step(now)
    samples = np.array(view.stop_recording("tab 1").samples)
    shape = motion_shape("left", samples)
    assert shape.moving_pairs > 200 and arm_like(shape), shape
    assert np.all(np.diff(samples[-100:], axis=0) == 0)  # a hold stays a hold


def test_a_recording_has_one_owner(stepped_view):
    from server.domain.errors import Conflict

    view = stepped_view
    view.start_recording("left", "tab 1", LOCAL)
    with pytest.raises(Conflict) as taken:
        view.start_recording("right", "tab 2", LOCAL)
    assert taken.value.code == "recording_in_progress" and "tab 1" in str(taken.value)
    with pytest.raises(Conflict) as stopped:
        view.stop_recording("tab 2")
    assert stopped.value.code == "recording_not_yours"
    assert view.recording_of("tab 2") is None and view.recording is not None  # another tab's going ends nothing
    view.step(0.0)
    assert view.recording_of("tab 1").owner == "tab 1" and view.recording is None


def test_the_view_cannot_be_taught_while_it_follows_a_robot(stepped_view):
    from server.domain.errors import Conflict
    from server.view.actions import move_cube

    view = stepped_view
    view.twin = lambda: "tcp://pepper.local:9559"
    for teach in (
        lambda: view.start_recording("left", "tab 1", LOCAL),
        lambda: move_cube(view, 0.3, 0.1),
        view.check_teachable,
    ):
        with pytest.raises(Conflict) as refused:
            teach()
        assert refused.value.code == "twin_following" and "disconnect" in str(refused.value)
    assert view.recording is None
