"""Teaching in the 3D view with a real browser: Chromium drags a joint slider and the hand gizmo
with the mouse, idle and with both cores busy, and the demo recorded is an arm's motion; two tabs have panels of their
own, and a recording ends with the tab that started it."""

from __future__ import annotations

import numpy as np
import pytest
import viser.transforms as tf
from playwright.sync_api import Page, expect

from server.robot.kinematics import arm_joint_names
from server.view.view import grasp_path
from tests.api.test_view_teaching import at_rest, load, recorded  # noqa: F401  (the load fixture)
from tests.e2e.browser import browser_page
from tests.live import LiveServer, free_port
from tests.view.motion import arm_like, motion_shape
from tests.waits import PAGE_S, http, until


@pytest.fixture
def view_server(tmp_path):
    port = free_port()
    # Chromium draws in software here: without shadows and an environment map, a frame takes a
    # fifth of the time, and every drag waits on frames.
    server = LiveServer(tmp_path / "data", workers=0, view=True, viser_port=port, view_lighting="plain").start()
    yield server, port
    server.stop()


def open_view(page: Page, port: int) -> None:
    page.goto(f"http://127.0.0.1:{port}/")
    page.get_by_text("Record (50 Hz)").wait_for()
    page.get_by_text("Arm joints").click()


def slider_thumb(page: Page, joint: str):
    """The thumb of the slider in ``joint``'s row of the panel."""
    label = page.get_by_text(joint, exact=True).first
    label.wait_for()
    row_y = label.bounding_box()["y"] + label.bounding_box()["height"] / 2
    thumbs = page.get_by_role("slider")
    for i in range(thumbs.count()):
        box = thumbs.nth(i).bounding_box()
        if box is not None and abs(box["y"] + box["height"] / 2 - row_y) < 12:
            return thumbs.nth(i)
    raise AssertionError(f"no slider beside {joint}")


def settled_box(page: Page, element) -> dict:
    """Where ``element`` is once the panel's folder has finished opening (its box stops moving)."""
    box = None
    while (now := element.bounding_box()) != box:
        box = now
        page.wait_for_timeout(200)
    return box


def drag(page: Page, thumb, dx: float, moves: int, pause_ms: int) -> None:
    """A hand's drag: press the thumb, move the mouse ``dx`` px in ``moves`` moves, let go."""
    thumb.scroll_into_view_if_needed()  # the panel scrolls: a thumb below its fold is out of the mouse's reach
    box = settled_box(page, thumb)
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, moves + 1):
        page.mouse.move(x + dx * k / moves, y)
        page.wait_for_timeout(pause_ms)  # the teacher's pace: the mouse is a hand, not a jump
    page.mouse.up()


def stop_and_store(page: Page, url: str, machine: str) -> np.ndarray:
    """Record half a second of the arm at rest, press Record to stop, and check the stored demo
    is an arm's motion; its samples ``(T,5)``."""
    held_from = recorded(url)
    until(lambda: recorded(url) > held_from + 25, "half a second at rest recorded")
    page.get_by_text("Record (50 Hz)").click()
    expect(page.get_by_text("saved demo")).to_be_visible()
    (demo,) = http.get(f"{url}/api/demos").json()["data"]
    samples = np.array(http.get(f"{url}/api/demos/{demo['id']}").json()["samples"])
    shape = motion_shape("left", samples, demo["rate_hz"])
    assert demo["source"] == "sim" and shape.moving_pairs > 50 and arm_like(shape), (machine, shape)
    return samples


def test_a_slider_dragged_with_the_mouse_records_the_motion_of_an_arm(view_server, load):  # noqa: F811
    server, port = view_server
    with browser_page(webgl=True) as page:
        open_view(page, port)
        page.get_by_text("Record (50 Hz)").click()
        until(lambda: http.get(f"{server.url}/api/view/state").json()["recording"], "the recording starting")
        thumb = slider_thumb(page, "LShoulderPitch")
        drag(page, thumb, -25, 30, 40)  # the track is some 120 px for 4 rad
        drag(page, slider_thumb(page, "LElbowRoll"), 12, 20, 60)
        drag(page, slider_thumb(page, "LShoulderPitch"), 10, 15, 30)
        until(lambda: at_rest(server.url), "the arm arriving where the sliders were left")
        samples = stop_and_store(page, server.url, load)
    assert np.ptp(samples[:, 0]) > 0.2  # the drag moved the shoulder


def screen_point(camera, point: np.ndarray, canvas: dict) -> tuple[float, float]:
    """Where world point ``(3,)`` is on the page, seen by a tab's camera (viser's: OpenCV axes,
    vertical field of view) drawing the canvas ``canvas``."""
    world_from_camera = tf.SO3(np.asarray(camera.wxyz)).as_matrix()
    x, y, z = world_from_camera.T @ (np.asarray(point) - np.asarray(camera.position))
    focal = 0.5 * canvas["height"] / np.tan(camera.fov / 2)
    return canvas["x"] + canvas["width"] / 2 + focal * x / z, canvas["y"] + canvas["height"] / 2 + focal * y / z


def drag_gizmo_arrow(page: Page, camera, canvas: dict, hand: np.ndarray, axis: np.ndarray, moves: int) -> None:
    """Take the hand gizmo's arrow along ``axis`` ``(3,)`` at 8 cm from the hand and pull it 8 cm
    further with the mouse, at a hand's pace."""
    start = screen_point(camera, hand + 0.08 * axis, canvas)
    end = screen_point(camera, hand + 0.16 * axis, canvas)
    page.mouse.move(*start)
    page.mouse.down()
    for k in range(1, moves + 1):
        page.mouse.move(start[0] + (end[0] - start[0]) * k / moves, start[1] + (end[1] - start[1]) * k / moves)
        page.wait_for_timeout(50)
    page.mouse.up()


def hand_now(url: str) -> np.ndarray:
    posture = http.get(f"{url}/api/view/state").json()["posture"]
    return grasp_path("left", np.array([posture[n] for n in arm_joint_names("left")])[None])[0]


def test_the_hand_gizmo_dragged_with_the_mouse_records_the_motion_of_an_arm(view_server, load):  # noqa: F811
    server, port = view_server
    view = server.app.state.view
    with browser_page(webgl=True) as page:
        open_view(page, port)
        (client,) = until(lambda: list(view.server.get_clients().values()), "the tab connecting")
        canvas = settled_box(page, page.locator("canvas").first)
        page.get_by_text("Record (50 Hz)").click()
        until(lambda: http.get(f"{server.url}/api/view/state").json()["recording"], "the recording starting")
        for axis in ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)):  # out, up, back in
            drag_gizmo_arrow(page, client.camera, canvas, hand_now(server.url), np.array(axis), 20)
            until(lambda: at_rest(server.url), "the arm arriving where the hand was dragged")
        assert http.get(f"{server.url}/api/view/state").json()["moved_by"].startswith("tab ")
        samples = stop_and_store(page, server.url, load)
    path = grasp_path("left", samples)
    assert np.ptp(path[:, 2]) > 0.04  # the hand went up with the gizmo


def test_each_tab_has_its_panel_and_a_recording_ends_with_its_tab(view_server):
    server, port = view_server
    with browser_page(webgl=True) as first:
        second = first.context.browser.new_page(viewport=first.viewport_size)  # another browser's tab
        second.set_default_timeout(PAGE_S * 1000)
        open_view(first, port)
        open_view(second, port)
        first.get_by_text("Record (50 Hz)").click()
        owner = until(lambda: http.get(f"{server.url}/api/view/state").json()["recording"], "recording")["owner"]
        expect(first.get_by_role("checkbox", name="Record (50 Hz)")).to_be_checked()  # a panel each:
        expect(second.get_by_text(f"{owner} is recording")).to_be_visible()  # the other tab is told
        second_record = second.get_by_role("checkbox", name="Record (50 Hz)")
        expect(second_record).to_be_disabled()
        drag(first, slider_thumb(first, "LShoulderPitch"), -20, 25, 40)
        until(lambda: at_rest(server.url), "the arm arriving")
        until(lambda: http.get(f"{server.url}/api/view/state").json()["recording"]["samples"] > 60, "over a second")
        first.close()  # the tab goes with its recording running
        until(lambda: http.get(f"{server.url}/api/view/state").json()["recording"] is None, "the recording ending")
        expect(second_record).to_be_enabled()
        expect(second_record).not_to_be_checked()
    (demo,) = until(lambda: http.get(f"{server.url}/api/demos").json()["data"], "the interrupted demo stored")
    assert "interrupted" in demo["tags"] and f"its tab ({owner}) closed while recording" in demo["notes"]


def test_while_the_view_follows_a_robot_its_teaching_controls_are_locked(view_server, robot_url):
    server, port = view_server
    with browser_page(webgl=True) as page:
        open_view(page, port)
        record = page.get_by_role("checkbox", name="Record (50 Hz)")
        expect(record).to_be_enabled()
        assert http.post(f"{server.url}/api/link", json={"url": robot_url}).json()["connected"]
        expect(page.get_by_text(f"Locked: the 3D view follows the robot at {robot_url}")).to_be_visible()
        expect(record).to_be_disabled()
        expect(page.get_by_role("button", name="Capture target")).to_be_disabled()
        before = http.get(f"{server.url}/api/view/state").json()
        thumb = slider_thumb(page, "LShoulderPitch")
        drag(page, thumb, -20, 10, 30)  # refused: the slider is put back where the robot's joint is
        twin = before["posture"]["LShoulderPitch"]
        until(lambda: abs(float(thumb.get_attribute("aria-valuenow")) - twin) < 2e-3, "the slider put back")
        state = http.get(f"{server.url}/api/view/state").json()
        assert not state["moving"]["left"] and state["moved_by"] == before["moved_by"]  # no tab moved the arm
        assert state["posture"]["LShoulderPitch"] == pytest.approx(twin, abs=1e-4)
        http.delete(f"{server.url}/api/link")
        expect(record).to_be_enabled()
        expect(page.get_by_text("Locked:")).to_be_hidden()
