"""The 3D view: replays, overlays, decision regions and teaching in simulation (viser)."""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser

from server.core.roles import Principal
from server.domain.errors import Conflict
from server.evaluation.coverage import BenchMap
from server.evaluation.evaluate import end_effector_errors_mm
from server.learning.hand_selector import HandSelector
from server.learning.safety import speed_limits
from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import ARMS, Arm, arm_fk, arm_joint_names, arm_limits, head_limits, rest_posture
from server.sim.arm_motion import JointFollower
from server.view.access import WriteAccess
from server.view.playback import SPEEDS, Playback
from server.view.scene import (
    TORSO,
    add_robot,
    add_workbench,
    draw_ghost_arm,
    place_camera_frustum,
    place_cube,
    set_initial_camera,
)
from server.view.shown import API_OWNER, RECORD_RATE_HZ, Shown

log = logging.getLogger(__name__)

FRAME_S = 1 / 30
TICK_S = 1 / RECORD_RATE_HZ
# A stall of the server's clock up to this long is caught up tick by tick (the recording keeps the
# real duration); after a longer one the arm's time resumes from now rather than burst through it.
MAX_CATCH_UP_TICKS = 25
# The simulated arm's dynamics while it is taught: NAOqi's joint speed limits (as the safety filter
# plays them), full speed reached in no less than ACCELERATION_TIME_S and full acceleration in no
# less than JERK_TIME_S: a teacher's motion, neither the GUI's jumps nor a motor's snap.
ACCELERATION_TIME_S = 0.5
JERK_TIME_S = 0.2
# The path is planned a little inside the limits: a demo's samples are stored as float32, whose
# rounding (~6e-8 rad) alone moves a speed change at full acceleration ~1e-4 past the limit.
PLANNING_MARGIN = 0.99
SLIDER_DECIMALS = 3  # what the joint sliders show: a milliradian


def teaching_limits(arm: Arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The simulated arm's velocity ``(5,)`` rad/s, acceleration rad/s² and jerk rad/s³ limits."""
    velocity = np.asarray(speed_limits(arm), float)
    acceleration = velocity / ACCELERATION_TIME_S
    return velocity, acceleration, acceleration / JERK_TIME_S


def arm_follower(arm: Arm, posture: np.ndarray) -> JointFollower:
    velocity, acceleration, jerk = (PLANNING_MARGIN * limit for limit in teaching_limits(arm))
    lower, upper = arm_limits(arm)
    return JointFollower(posture, velocity, acceleration, jerk, lower, upper, TICK_S)


def tab_owner(client_id: int) -> str:
    return f"tab {client_id}"


@dataclass
class ViewRecording:
    """A recording in the 3D view: one sample ``(5,)`` of ``arm`` a tick, for the one ``owner``
    (a tab, or the API) that started it and alone may stop it; ``by``, who its demo will be of."""

    arm: Arm
    owner: str
    by: Principal
    samples: list[np.ndarray] = field(default_factory=list)


def grasp_path(arm: Arm, samples: np.ndarray) -> np.ndarray:
    """World-frame grasp-point positions ``(T,3)`` along joint samples ``(T,5)``."""
    return arm_fk(arm, samples)[0] + TORSO


def error_colours(error_mm: np.ndarray, good_mm: float = 5.0, bad_mm: float = 20.0) -> np.ndarray:
    """RGB ``(N,3)`` uint8 for errors ``(N,)``: green up to ``good_mm``, yellow between, red from ``bad_mm``."""
    t = np.clip((np.asarray(error_mm, float) - good_mm) / (bad_mm - good_mm), 0.0, 1.0)
    red = np.where(t < 0.5, 2 * t, 1.0)
    green = np.where(t < 0.5, 1.0, 2 * (1 - t))
    return (np.column_stack([red, green, np.zeros_like(t)]) * 210 + 30).astype(np.uint8)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """Points ``(T,3)`` → line segments ``(T-1,2,3)``."""
    return np.stack([points[:-1], points[1:]], axis=1)


class TeachView:
    """One viser server showing Pepper; every scene change goes through these methods."""

    def __init__(
        self,
        server: viser.ViserServer,
        camera: CameraModel | None = None,
        run_clock: bool = True,
        access: WriteAccess | None = None,
        lighting: str = "full",
    ) -> None:
        """``run_clock=False`` leaves time to the caller: nothing moves until ``step`` is called.
        ``access`` says which tabs may move the robot (default: any tab of the view's own page);
        ``lighting``: ``Settings.view_lighting``."""
        self.server = server
        self.access = access or WriteAccess(server, None)
        self.camera = camera or CameraModel()
        self.lock = threading.RLock()
        add_workbench(server, lighting)
        set_initial_camera(server)
        self.robot = add_robot(server)
        self.joint_names = list(self.robot.get_actuated_joint_names())
        self.posture = dict.fromkeys(self.joint_names, 0.0)
        for arm in ARMS:
            self.posture.update(zip(arm_joint_names(arm), rest_posture(arm), strict=True))
        self.head = (0.2, 0.0)
        self._frustum_head: tuple[float, float] | None = None  # the head angles the frustum shows
        self.cube_xy = wb.PLACEMENTS[20].copy()
        self.shown: Shown | None = None
        self.playback = Playback(1, 50.0)
        self.recording: ViewRecording | None = None
        # A drag or a slider sets an arm's goal; the clock moves the arm there as an arm moves, so
        # a gizmo that updates a few times a second still records a smooth 50 Hz motion.
        self.followers = {arm: arm_follower(arm, self.arm_posture(arm)) for arm in ARMS}
        self.moved_by = "nobody yet"  # who last moved the shared robot, as the panel says
        self._mover_shown = ""
        # The connected robot the view follows as its twin (its address), or None: while there is
        # one, the view only shows; teaching it would record the twin fighting the controls.
        self.twin: Callable[[], str | None] = lambda: None
        self.on_change: list[Callable[[], None]] = []  # told when the recording or the lock changes
        self._twin_seen: str | None = None
        self._last_step: float | None = None
        self._next_tick: float | None = None
        place_cube(server, self.cube_xy)
        self._build_gui()
        self._apply()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        if run_clock:
            self._thread.start()

    # --- robot state -------------------------------------------------------------------------

    def arm_posture(self, arm: Arm) -> np.ndarray:
        return np.array([self.posture[n] for n in arm_joint_names(arm)])

    def set_arm(self, arm: Arm, q: np.ndarray) -> None:
        """Put the arm at ``q`` ``(5,)`` at once (clipped to its limits), at rest."""
        with self.lock:
            self.followers[arm].place(q)
            self.posture.update(zip(arm_joint_names(arm), self.followers[arm].position, strict=True))
            self._apply()

    def move_arm_towards(self, arm: Arm, q: np.ndarray, mover: str = API_OWNER) -> None:
        """Ask the arm to go to ``q`` ``(5,)``; each tick of the clock moves it along a velocity-,
        acceleration- and jerk-limited path there. ``mover``: who asks, as the panel shows."""
        with self.lock:
            self.followers[arm].move_to(q)
            self.moved_by = mover
            self._apply()

    def locked_by_twin(self) -> str | None:
        """Why the view may not be taught now (it follows a connected robot), or None."""
        url = self.twin()
        if url is None:
            return None
        return (
            f"the 3D view follows the robot at {url}: its teaching controls are locked so that "
            "nothing records the twin; disconnect the robot on the Robot page to teach in simulation"
        )

    def check_teachable(self) -> None:
        """Conflict (code ``twin_following``) while the view follows a connected robot."""
        reason = self.locked_by_twin()
        if reason is not None:
            raise Conflict(reason, code="twin_following")

    def start_recording(self, arm: Arm, owner: str, by: Principal) -> None:
        """Record ``arm`` for ``owner`` (``by``: who signed in there); Conflict while another
        recording runs or the twin follows."""
        with self.lock:
            self.check_teachable()
            if self.recording is not None:
                raise Conflict(
                    f"{self.recording.owner} is recording the {self.recording.arm} arm: it alone may stop it",
                    code="recording_in_progress",
                )
            self.set_playing(False)
            self.recording = ViewRecording(arm, owner, by)
        self._changed()

    def stop_recording(self, owner: str) -> ViewRecording:
        """End ``owner``'s recording and hand it over; Conflict when there is none or it is another's."""
        with self.lock:
            if self.recording is None:
                raise Conflict("the 3D view is not recording", code="not_recording")
            if self.recording.owner != owner:
                raise Conflict(
                    f"{self.recording.owner} is recording: only it may stop its recording", code="recording_not_yours"
                )
            recording, self.recording = self.recording, None
        self._changed()
        return recording

    def recording_of(self, owner: str) -> ViewRecording | None:
        """End the recording ``owner`` started, if it started the one running (its tab went)."""
        with self.lock:
            if self.recording is None or self.recording.owner != owner:
                return None
        return self.stop_recording(owner)

    def _changed(self) -> None:
        for listener in list(self.on_change):
            try:
                listener()
            except Exception:  # a listener's failure (a database gone) must not stop the view's clock
                log.exception("a 3D view listener failed")

    def set_head(self, pitch: float, yaw: float) -> None:
        with self.lock:
            self.head = (pitch, yaw)
            self.posture["HeadPitch"], self.posture["HeadYaw"] = pitch, yaw
            self._apply()

    def follow(self, joints: dict[str, float]) -> None:
        """The twin: the connected robot's joints (NAOqi's names) as they are now, except while a
        replay plays (a plan previewed on the robot's posture)."""
        with self.lock:
            if self.shown is not None and self.playback.playing:
                return
            known = {n: v for n, v in joints.items() if n in self.posture}
            if all(abs(self.posture[n] - v) < 1e-4 for n, v in known.items()):
                return
            self.posture.update(known)
            for arm, follower in self.followers.items():
                follower.place(self.arm_posture(arm))
            self.head = (self.posture["HeadPitch"], self.posture["HeadYaw"])
            self.moved_by = "the connected robot (the twin)"
            self._apply()

    def _apply(self) -> None:
        # Only what changed is sent: a replay frame moves one arm, and each message is CPU that the
        # API beside the view would otherwise have.
        with self.server.atomic():
            if self.moved_by != self._mover_shown:
                self.gui_mover.content = f"**Robot moved by:** {self.moved_by}"
                self._mover_shown = self.moved_by
            self.robot.update_cfg(np.array([self.posture[n] for n in self.joint_names]))
            if self.head != self._frustum_head:
                place_camera_frustum(self.server, *self.head, self.camera)
                self._frustum_head = self.head
            for name, value in self._slider_values().items():
                slider = self.gui_joints.get(name)
                if slider is not None and slider.value != (shown := round(float(value), SLIDER_DECIMALS)):
                    slider.value = shown  # type: ignore[misc]  # viser: setter apart from getter

    def _slider_values(self) -> dict[str, float]:
        # An arm's sliders show where it was asked to go: set to its moving posture, a slider being
        # dragged would be pulled back under the mouse.
        values = dict(self.posture)
        for arm, follower in self.followers.items():
            if follower.goal is not None:
                values.update(zip(arm_joint_names(arm), follower.goal.tolist(), strict=True))
        return values

    # --- replay --------------------------------------------------------------------------------

    def show(self, shown: Shown) -> dict:
        """Replace what is replayed: traces, ghosts at start and end, the taught J_T and its error."""
        if not shown.tracks:
            raise ValueError("nothing to show")
        with self.lock, self.server.atomic():
            if self.shown is not None:
                self.server.scene.remove_by_name("/replay")
            self.server.scene.remove_by_name("/regions")  # a new Show starts from a clean bench
            self.shown = shown
            for i, track in enumerate(shown.tracks):
                path = grasp_path(track.arm, track.samples)
                self.server.scene.add_line_segments(
                    f"/replay/{i}/trace", polyline_segments(path), track.colour, thickness=0.003
                )
            first = shown.tracks[0]
            for arm, taught in shown.taught.items():
                target_point = grasp_path(arm, taught[None])[0]  # type: ignore[arg-type]
                mine = [t for t in shown.tracks if t.arm == arm]
                end_point = grasp_path(arm, mine[0].samples[-1:])[0] if mine else target_point  # type: ignore[arg-type]
                error = end_effector_errors_mm(arm, mine[0].samples[-1:], taught[None])[0] if mine else 0.0  # type: ignore[arg-type]
                self.server.scene.add_line_segments(
                    f"/replay/error_{arm}", np.array([[end_point, target_point]]), (200, 0, 0), thickness=0.002
                )
                self.server.scene.add_label(f"/replay/error_{arm}/label", f"{error:.1f} mm", position=target_point)
                self.server.scene.add_icosphere(
                    f"/replay/taught_{arm}", radius=0.008, color=(220, 0, 0), position=target_point, opacity=0.5
                )
            draw_ghost_arm(self.server, "/replay/ghost_start", first.arm, first.samples[0], (40, 170, 40))
            draw_ghost_arm(self.server, "/replay/ghost_end", first.arm, first.samples[-1], (40, 40, 210))
            for arm, taught in shown.taught.items():
                draw_ghost_arm(self.server, f"/replay/ghost_taught_{arm}", arm, taught, (220, 30, 30))
            start_point, end_point = grasp_path(first.arm, first.samples[[0, -1]])
            self.server.scene.add_icosphere("/replay/start", radius=0.01, color=(0, 160, 0), position=start_point)
            self.server.scene.add_icosphere("/replay/end", radius=0.01, color=(0, 0, 200), position=end_point)
            self.playback = Playback(
                max(len(t.samples) for t in shown.tracks),
                shown.rate_hz,
                speed=self.playback.speed,
                loop=self.gui_loop.value,
            )
            # A new replay starts paused, and the panel says so.
            self.gui_play.value = False  # type: ignore[misc]  # viser: setter apart from getter
            self.gui_time.max = max(self.playback.duration_s, 0.01)
            self.gui_title.content = f"**Showing:** {shown.title}"
            self._show_sample(0)
        return shown.summary()

    def set_playing(self, playing: bool) -> None:
        """Play or pause the replay; the panel's Play box is the one truth of which it is."""
        with self.lock:
            self.playback.playing = playing and self.shown is not None
            self.gui_play.value = self.playback.playing  # type: ignore[misc]  # viser: setter apart from getter
            self._note_replay()

    def _note_replay(self) -> None:
        if self.playback.playing and self.shown is not None:
            self.moved_by = f"the replay ({self.shown.title})"

    def _show_sample(self, index: int) -> None:
        if self.shown is None:
            return
        for track in (
            self.shown.tracks[:1] + [t for t in self.shown.tracks[1:] if t.arm != self.shown.tracks[0].arm][:1]
        ):
            sample = track.samples[min(index, len(track.samples) - 1)]
            self.followers[track.arm].place(sample)
            self.posture.update(zip(arm_joint_names(track.arm), sample, strict=True))
        self._apply()

    def step(self, now: float) -> None:
        """Advance replay, the arm's motion and recording to time ``now`` (seconds, any monotonic
        origin). The arm moves and is sampled on a fixed clock of TICK_S ticks, so what is recorded
        does not depend on when, or how often, this is called. Nothing is recorded while the view
        follows a connected robot: the twin's motion is not a teacher's."""
        twin = self.twin()
        with self.lock:
            dt = 0.0 if self._last_step is None else now - self._last_step
            self._last_step = now
            if self.shown is not None and self.playback.playing:
                self._show_sample(self.playback.advance(dt))
                self.gui_time.value = self.playback.time_s  # type: ignore[misc]  # viser: setter apart from getter
                if not self.playback.playing:  # the end, without Loop: untick Play
                    self.gui_play.value = False
            if self._next_tick is None:
                self._next_tick = now
            # The slack: a clock's float steps around 1/50 s.
            due = int(np.floor((now - self._next_tick) / TICK_S + 1e-6)) + 1 if now + 1e-9 >= self._next_tick else 0
            if due > MAX_CATCH_UP_TICKS:
                self._next_tick, due = now, 1
            moved = False
            for _ in range(due):
                moved |= self._tick(record=twin is None)
                self._next_tick += TICK_S
            if moved:
                self._apply()
        if twin != self._twin_seen:
            self._twin_seen = twin
            self._changed()

    def _tick(self, record: bool) -> bool:
        """One tick of the arm's motion and, if ``record``, of the recording; whether an arm moved."""
        moved = False
        for arm, follower in self.followers.items():
            if follower.moving:
                self.posture.update(zip(arm_joint_names(arm), follower.tick(), strict=True))
                moved = True
        if self.recording is not None and record:
            self.recording.samples.append(self.arm_posture(self.recording.arm))
        return moved

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.step(time.perf_counter())
            time.sleep(min(FRAME_S, TICK_S))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)

    # --- decision regions ------------------------------------------------------------------------

    def show_decision_regions(self, selector: HandSelector, resolution: int = 60) -> dict:
        """Colour the bench by the SVM's arm for the current head orientation; the boundary in black."""
        pitch, yaw = self.head
        xs = np.linspace(*wb.BENCH_X_RANGE, resolution)
        ys = np.linspace(*wb.BENCH_Y_RANGE, resolution)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        points = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, wb.CUBE_TOP_Z)])
        uv, depth = project(self.camera, points, pitch, yaw)
        visible = (depth > 0) & np.all((uv >= 0) & (uv <= 1), axis=1)
        if not visible.any():
            raise ValueError("the camera sees none of the bench at these head angles")
        features = np.column_stack([uv, np.full(len(uv), pitch), np.full(len(uv), yaw)])
        labels = np.full(len(points), -1)
        labels[visible] = selector.predict(features[visible])
        grid = labels.reshape(gx.shape)
        boundary = np.zeros_like(grid, bool)
        boundary[:-1] |= (grid[:-1] != grid[1:]) & (grid[:-1] >= 0) & (grid[1:] >= 0)
        boundary[:, :-1] |= (grid[:, :-1] != grid[:, 1:]) & (grid[:, :-1] >= 0) & (grid[:, 1:] >= 0)
        colours = np.array([(120, 160, 230), (250, 170, 90)])[np.clip(labels, 0, 1)]
        colours[boundary.ravel()] = (0, 0, 0)
        world = points + TORSO + np.array([0, 0, 0.002 - wb.CUBE_TOP_Z + wb.BENCH_TOP_Z])
        with self.server.atomic():
            self.server.scene.add_point_cloud(
                "/regions", world[visible], colours[visible].astype(np.uint8), point_size=0.006, point_shape="square"
            )
            edge = np.array([wb.BENCH_X_RANGE[1], 0.0, world[0, 2] + 0.02])
            self.server.scene.add_label("/regions/legend_left", "blue: left arm", position=edge + (0, 0.3, 0))
            self.server.scene.add_label("/regions/legend_right", "orange: right arm", position=edge - (0, 0.3, 0))
        return {
            "visible_points": int(visible.sum()),
            "left": int((labels == 0).sum()),
            "right": int((labels == 1).sum()),
        }

    def show_bench_map(self, bench_map: BenchMap, suggestions: list[dict]) -> None:
        """A generator's bench map as coloured squares on the bench (green under 5 mm, through
        yellow to red at 20 mm and beyond) and a red flag at each "teach here next" placement."""
        top = TORSO[2] + wb.BENCH_TOP_Z + 0.003
        world = np.column_stack([bench_map.xy, np.full(len(bench_map.xy), top)])
        with self.server.atomic():
            self.server.scene.add_point_cloud(
                f"/bench_map/{bench_map.arm}",
                world,
                error_colours(bench_map.error_mm),
                point_size=0.018,
                point_shape="square",
            )
            for i, s in enumerate(suggestions):
                self.server.scene.add_icosphere(
                    f"/bench_map/{bench_map.arm}/teach_next/{i}",
                    radius=0.012,
                    color=(220, 20, 60),
                    position=(s["x"], s["y"], top + 0.06),
                )
                self.server.scene.add_line_segments(
                    f"/bench_map/{bench_map.arm}/teach_next/{i}/pole",
                    np.array([[[s["x"], s["y"], top], [s["x"], s["y"], top + 0.06]]]),
                    (220, 20, 60),
                    thickness=3.0,
                )

    def clear_overlays(self) -> None:
        """Take the bench maps, the decision regions and their training points off the bench (what
        is replayed stays): overlays otherwise pile up, one per press."""
        with self.server.atomic():
            self.server.scene.remove_by_name("/bench_map")  # every arm's map under it (viser makes the parent)
            self.server.scene.remove_by_name("/regions")

    def show_training_points(self, bench_points: np.ndarray, labels: np.ndarray) -> None:
        """Training observations' bench points ``(N,2)`` coloured by arm label ``(N,)``."""
        world = np.column_stack([bench_points, np.full(len(bench_points), TORSO[2] + wb.CUBE_TOP_Z + 0.01)])
        colours = np.array([(20, 60, 200), (220, 100, 0)], np.uint8)[labels]
        self.server.scene.add_point_cloud(
            "/regions/observations", world, colours, point_size=0.012, point_shape="diamond"
        )

    # --- GUI ---------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.gui_title = gui.add_markdown("**Showing:** nothing yet: press *show in 3D* in the web UI")
        self.gui_mover = gui.add_markdown("")
        with gui.add_folder("Replay"):
            self.gui_play = gui.add_checkbox("Play", False)
            self.gui_loop = gui.add_checkbox("Loop", True)
            self.gui_speed = gui.add_dropdown("Speed", [f"{s:g}x" for s in SPEEDS], initial_value="1x")
            self.gui_time = gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0)

        @self.gui_play.on_update
        def _(_) -> None:
            with self.lock:
                self.playback.playing = self.gui_play.value
                self._note_replay()

        @self.gui_loop.on_update
        def _(_) -> None:
            self.playback.loop = self.gui_loop.value

        @self.gui_speed.on_update
        def _(_) -> None:
            self.playback.set_speed(float(self.gui_speed.value.rstrip("x")))

        @self.gui_time.on_update
        def _(_) -> None:
            with self.lock:
                if not self.playback.playing:
                    self.playback.seek(self.gui_time.value)
                    self._show_sample(self.playback.index)

        self.gui_joints: dict[str, viser.GuiInputHandle] = {}
        step = 10**-SLIDER_DECIMALS
        with gui.add_folder("Head (what the mouth camera sees)"):  # open: capturing a target needs it
            lower_h, upper_h = head_limits()
            for name, lo, hi in (("HeadPitch", lower_h[0], upper_h[0]), ("HeadYaw", lower_h[1], upper_h[1])):
                self.gui_joints[name] = gui.add_slider(name, float(lo), float(hi), step, float(self.posture[name]))
        with gui.add_folder("Arm joints", expand_by_default=False):
            for arm in ARMS:
                lower, upper = arm_limits(arm)
                for name, lo, hi in zip(arm_joint_names(arm), lower, upper, strict=True):
                    self.gui_joints[name] = gui.add_slider(name, float(lo), float(hi), step, float(self.posture[name]))
        for name, handle in self.gui_joints.items():
            handle.on_update(functools.partial(self._slider_moved, name))

    def _slider_moved(self, name: str, event) -> None:
        with self.lock:
            value = float(self.gui_joints[name].value)
            if abs(self._slider_values()[name] - value) <= 0.5 * 10**-SLIDER_DECIMALS:  # our own rounded echo
                return
            lock = self.locked_by_twin()
            if self.access.denies(event) or lock is not None:  # put it back
                if lock is not None and event.client is not None:
                    event.client.add_notification("Following the robot", lock, color="yellow", auto_close_seconds=8)
                self.gui_joints[name].value = round(self._slider_values()[name], SLIDER_DECIMALS)  # type: ignore[misc]  # viser: setter apart from getter
                return
            self.set_playing(False)  # the user took the robot over: the replay must not fight them
            mover = API_OWNER if event.client_id is None else tab_owner(event.client_id)
            arm = next((a for a in ARMS if name in arm_joint_names(a)), None)
            if arm is not None:  # a goal: the arm moves there as an arm does, never in a jump
                follower = self.followers[arm]
                goal = (follower.goal if follower.goal is not None else follower.position).copy()
                goal[arm_joint_names(arm).index(name)] = value
                self.move_arm_towards(arm, goal, mover)
                return
            self.posture[name] = value
            self.head = (self.posture["HeadPitch"], self.posture["HeadYaw"])
            self._apply()
