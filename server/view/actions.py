"""What the 3D view does with the rest of the program: the database, the simulator, the models.

Each function is what a GUI button or ``POST /api/view/show`` runs; they go through the same
storage code as the HTTP API (recordings → demo, targets + observations).
"""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np
import viser
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.records import FormatError
from server.core.roles import Principal
from server.domain import coverage
from server.domain.demos import motion_samples
from server.domain.errors import Conflict, Invalid, get_or_raise
from server.domain.recordings import save_samples_as_demo
from server.domain.targets import Sighting, create_target
from server.evaluation.closed_loop import EXECUTION_RATE_HZ, grasp_once, off_grid_placements
from server.jobs.snapshot import DataSnapshot, learned_from
from server.learning.dataset import observation_features
from server.learning.pipeline import held_out_indices
from server.learning.policy import ArmPolicy
from server.learning.safety import speed_limits, timed
from server.learning.template import motion_span, resample
from server.robot import workbench as wb
from server.robot.kinematics import ARMS, Arm, arm_fk, arm_joint_names, as_arm, solve_grasp_ik
from server.robot.robot_model import RobotModel
from server.robot.vision import detect_mark, encode_png
from server.serving import NoModel, generator_of, serving_policy, serving_row, serving_selector
from server.sim.demonstrator import APPROACH_TOL
from server.sim.scene import SceneHolder
from server.view.scene import TORSO, place_cube
from server.view.shown import PALETTE, RECORD_RATE_HZ, Shown, Track
from server.view.view import TeachView, ViewRecording, grasp_path, tab_owner
from storage.artifacts import ArtifactStore
from storage.models import Dataset, Demo, Model, Template

HOLD_KEPT_S = 0.2  # of the stillness before and after the motion, kept when a recording is saved
SHORTEST_INTERRUPTED_S = 1.0  # a recording cut short by its tab's going is kept from this long


def save_view_recording(session: Session, recording: ViewRecording, interrupted: str | None = None) -> int | None:
    """Store a recording of the view as a demo (see ``save_recording``); returns its id. One cut
    short (``interrupted`` says why) is tagged so, or dropped (None) when under a second or still."""
    samples = np.array(recording.samples).reshape(-1, 5)
    if interrupted is None:
        return save_recording(session, recording.arm, samples, RECORD_RATE_HZ, recording.by)
    if len(samples) < SHORTEST_INTERRUPTED_S * RECORD_RATE_HZ:
        return None
    try:
        return save_recording(session, recording.arm, samples, RECORD_RATE_HZ, recording.by, interrupted)
    except Invalid:  # the arm never moved: nothing was taught
        return None


def rehearsed(view: TeachView, recording: ViewRecording) -> str:
    """A practice recording, replayed in the view and described; nothing of it is stored."""
    samples = np.array(recording.samples).reshape(-1, 5)
    if len(samples) < 2:
        return "practice: nothing was recorded; nothing stored"
    seconds = (len(samples) - 1) / RECORD_RATE_HZ
    view.show(
        Shown(
            f"practice ({recording.arm} arm, not stored)", RECORD_RATE_HZ, [Track(recording.arm, samples, "practice")]
        )
    )
    view.set_playing(True)
    return f"practice: {len(samples)} samples over {seconds:.1f} s, replayed here; nothing stored"


def save_recording(
    session: Session, arm: Arm, samples: np.ndarray, rate_hz: float, by: Principal, interrupted: str | None = None
) -> int:
    """Store samples ``(T,5)`` captured in the view as a demo (source ``sim``, ``by``'s); returns its id.

    The holds before the arm starts and after it stops are trimmed to HOLD_KEPT_S; a motion faster
    than the safety filter's joint speeds is kept but tagged ``too-fast``, with the joint named; a
    recording cut short is tagged ``interrupted``, with ``interrupted`` (why) in its notes.
    Invalid when the arm never moved."""
    if len(samples) < 2 or np.ptp(samples, axis=0).max() < 1e-3:
        raise Invalid("nothing to save: the arm did not move while recording")
    start, end = motion_span(samples, rate_hz)
    margin = round(HOLD_KEPT_S * rate_hz)
    samples = samples[max(0, start - margin) : min(len(samples), end + margin + 1)]
    speeds = np.abs(np.diff(samples, axis=0)).max(axis=0) * rate_hz
    over = np.flatnonzero(speeds > speed_limits(arm) * 1.001)
    names, limits = arm_joint_names(arm), speed_limits(arm)
    tags = ["too-fast"] * bool(len(over)) + ["interrupted"] * (interrupted is not None)
    notes = [f"{names[j]} reached {speeds[j]:.2f} rad/s (limit {limits[j]:.2f})" for j in over]
    notes += [interrupted] if interrupted else []
    return save_samples_as_demo(session, arm, samples, rate_hz, "sim", by, tags, "; ".join(notes)).id


CAPTURE_TOLERANCE_M = 0.005  # a target is a grasp: the hand on the mark, within this


def capture_sighting(view: TeachView, holder: SceneHolder, arm: Arm) -> tuple[np.ndarray, Sighting]:
    """The arm's current posture ``(5,)`` and the mouth camera's view of the mark, as a capture
    keeps them. A running replay stops first; Invalid unless the hand's grasp point is within
    CAPTURE_TOLERANCE_M of the mark and the camera sees the mark from the head angles now;
    Conflict ``twin_following`` while the view follows a robot."""
    view.check_teachable()
    view.set_playing(False)
    posture = view.arm_posture(arm)
    miss = float(np.linalg.norm(arm_fk(arm, posture[None])[0][0] - wb.mark_centre(view.cube_xy)))
    if miss > CAPTURE_TOLERANCE_M:
        raise Invalid(
            f"the {arm} hand's grasp point is {1000 * miss:.0f} mm from the mark (at most "
            f"{1000 * CAPTURE_TOLERANCE_M:.0f} mm): move the hand onto the cube, or press 'Hand to the cube'"
        )
    pitch, yaw = view.head
    with holder.lock:
        holder.scene.place_cube(view.cube_xy)
        image = holder.scene.render_camera(pitch, yaw, view.camera)
    found = detect_mark(image)
    if not found.found:
        raise Invalid(f"the mouth camera does not see the mark: {found.reason}; turn the head towards the cube")
    return posture, Sighting(*found.centre(), pitch, yaw, image=encode_png(image), detected=True)


def capture_target(
    view: TeachView,
    session: Session,
    artifacts: ArtifactStore,
    holder: SceneHolder,
    arm: Arm,
    by: Principal,
    allow_duplicate: bool = False,
) -> int:
    """``capture_sighting`` stored as ``by``'s target: J_T with the sighting as its observation.
    Conflict (nothing stored) where the arm already grasps there or it would take another
    target's demos, unless ``allow_duplicate``."""
    posture, sighting = capture_sighting(view, holder, arm)
    target = create_target(
        session,
        artifacts,
        arm,
        posture,
        [sighting],
        "captured in the 3D view",
        meta={"cube_xy": view.cube_xy.tolist()},
        allow_duplicate=allow_duplicate,
        by=by.name,
    )
    return target.id


def styled_reach(view: TeachView, arm: Arm, point: np.ndarray):
    """Grasp IK in the teacher's grasp style from where the arm is, to ``point`` ``(3,)`` (torso
    frame); the replay pauses first, since the user is taking the robot over."""
    view.set_playing(False)
    approach, hand_up = wb.grasp_style(arm)
    return solve_grasp_ik(arm, point, approach, hand_up, view.arm_posture(arm), approach_tol=APPROACH_TOL)


def hand_to_cube(view: TeachView, arm: Arm) -> float:
    """Put the arm's hand on the mark; returns how far from the mark it got (m)."""
    view.check_teachable()
    result = styled_reach(view, arm, wb.mark_centre(view.cube_xy))
    view.set_arm(arm, result.q)
    return result.position_error


def grasp(view: TeachView, session: Session, artifacts: ArtifactStore, holder: SceneHolder, rng) -> dict:
    """The closed loop on the cube where the view has it; the executed motion is then replayed."""
    view.check_teachable()
    selector, selector_row = serving_selector(session, artifacts)
    served = {arm: serving_policy(session, artifacts, arm) for arm in ARMS}
    policies: dict[str, ArmPolicy] = {arm: policy for arm, (policy, _) in served.items()}
    models = ", ".join(
        [f"SVM #{selector_row.id}"]
        + [
            f"{arm} {row.kind} #{row.id}{' (accepted)' if row.decision == 'accepted' else ''}"
            for arm, (_, row) in served.items()
        ]
    )
    with holder.lock:
        trial = grasp_once(holder.scene, view.camera, selector, policies, view.cube_xy, False, rng)
        holder.scene.rest_arms()
    if trial.waypoints is not None and trial.chosen_arm is not None:
        motion = timed(np.array(trial.waypoints), trial.duration_s or 3.0, EXECUTION_RATE_HZ)
        verdict = "reached" if trial.success else "missed"
        view.show(
            Shown(
                f"grasp: {verdict}, {trial.distance_mm:.1f} mm from the mark",
                EXECUTION_RATE_HZ,
                [Track(as_arm(trial.chosen_arm), motion, "grasp")],
            )
        )
        view.set_playing(True)
    return {**{k: v for k, v in trial.__dict__.items() if k != "waypoints"}, "models": models}


def demo_shown(session: Session, demo_id: int) -> Shown:
    demo = get_or_raise(session, Demo, demo_id)
    return Shown(
        f"demo {demo.id} ({demo.arm}, {demo.status})",
        demo.rate_hz,
        [Track(as_arm(demo.arm), demo.array, f"demo {demo.id}")],
    )


def template_shown(session: Session, template_id: int) -> Shown:
    template = get_or_raise(session, Template, template_id)
    rate = (template.steps - 1) / template.duration_s
    tracks = [Track(template.arm, template.array, f"template {template.id}")]  # type: ignore[arg-type]
    for i, demo_id in enumerate(template.demo_ids[:5]):
        demo = session.get(Demo, demo_id)
        if demo is not None:
            resampled = resample(motion_samples(demo, demo.array), template.steps)
            tracks.append(Track(template.arm, resampled, f"demo {demo_id}", PALETTE[(i + 1) % len(PALETTE)]))  # type: ignore[arg-type]
    return Shown(f"template {template.id} ({template.method}) over its demos", rate, tracks)


def dataset_shown(session: Session, artifacts: ArtifactStore, dataset_id: int, rows: list[int]) -> Shown:
    dataset = get_or_raise(session, Dataset, dataset_id)
    with np.load(io.BytesIO(artifacts.path(dataset.artifact).read_bytes())) as arrays:
        trajectories = arrays["trajectories"]
    if any(not 0 <= r < len(trajectories) for r in rows):
        raise Invalid(f"rows: dataset {dataset_id} has rows 0..{len(trajectories) - 1}")
    tracks = [
        Track(dataset.arm, trajectories[r].astype(float), f"row {r}", PALETTE[i % len(PALETTE)])  # type: ignore[arg-type]
        for i, r in enumerate(rows)
    ]
    return Shown(f"dataset {dataset.id}: rows {rows}", 25 / 3.0, tracks)


def model_shown(session: Session, artifacts: ArtifactStore, model_id: int, count: int, rng) -> Shown:
    """A held-out grasp of a generator: ``count`` trajectories from perturbed starts (Fig. 5.3)."""
    model = get_or_raise(session, Model, model_id)
    if model.arm is None:
        raise Conflict(f"model {model_id} is a hand selector: show it with the decision regions")
    generator, meta = generator_of(model, artifacts)
    learned = learned_from(session, model)  # its held-out grasps are of the data it learned from
    data = learned.arm_data(model.arm, RobotModel.from_dict(meta.robot))  # the model's robot
    held_out = held_out_indices(data, meta)
    row = int(np.flatnonzero(np.isin(data.observation_target, held_out))[0])
    template = np.asarray(meta.template.mean)
    features = observation_features(data.observations[row : row + 1], meta.job.input_mode, data.camera, data.robot)[0]
    starts = template[0] + rng.uniform(-0.2, 0.2, (count, 5))
    generated = generator.generate(np.column_stack([np.tile(features, (count, 1)), starts]))
    rate = (len(template) - 1) / meta.template.duration_s
    tracks = [Track(model.arm, g, f"start {i}", PALETTE[i % len(PALETTE)]) for i, g in enumerate(generated)]  # type: ignore[arg-type]
    taught = data.targets[data.observation_target[row]]
    target_id = learned.target_ids(model.arm)[data.observation_target[row]]  # as the Targets page numbers it
    return Shown(
        f"model {model.id}: {count} starts for held-out target {target_id}",
        rate,
        tracks,
        {model.arm: taught},
    )


def add_teaching_gui(view: TeachView, sessions, artifacts: ArtifactStore, holder: SceneHolder) -> None:
    """Teach in simulation, each tab with a panel of its own (its arm, its Show choice, its gizmo):
    drag the hand, record at 50 Hz, capture targets, place the cube, grasp. A recording belongs to
    the tab that started it: no other tab can stop or take it over, and when its tab goes it ends
    as a demo tagged ``interrupted`` (dropped under a second). Only the tabs ``view.access`` lets
    write may move the robot or the cube, record or capture; nobody may while the view follows a
    connected robot."""
    panels: dict[int, Callable[[], None]] = {}

    def connected(client: viser.ClientHandle) -> None:
        refresh = add_teaching_panel(view, client, sessions, artifacts, holder)
        panels[client.client_id] = refresh
        view.on_change.append(refresh)

    def gone(client: viser.ClientHandle) -> None:
        refresh = panels.pop(client.client_id, None)
        if refresh is not None:
            view.on_change.remove(refresh)
        recording = view.recording_of(tab_owner(client.client_id))
        if recording is not None:
            with sessions() as session:
                save_view_recording(
                    session, recording, f"its tab ({tab_owner(client.client_id)}) closed while recording"
                )

    def twin_took_over() -> None:
        """A robot connected while the view recorded: what was taught until then is kept."""
        if view.locked_by_twin() is None:
            return
        with view.lock:
            owner = None if view.recording is None else view.recording.owner
        recording = None if owner is None else view.recording_of(owner)
        if recording is not None:
            with sessions() as session:
                save_view_recording(session, recording, "the view began following a connected robot")

    view.on_change.append(twin_took_over)
    view.server.on_client_connect(connected)
    view.server.on_client_disconnect(gone)


def add_teaching_panel(
    view: TeachView, client: viser.ClientHandle, sessions, artifacts: ArtifactStore, holder: SceneHolder
) -> Callable[[], None]:
    """One tab's Show and Teach folders and hand gizmo; returns what updates them when the view's
    recording or lock changes."""
    gui = client.gui
    access = view.access
    me = tab_owner(client.client_id)
    rng = np.random.default_rng()
    with gui.add_folder("Show"):
        gui_kind = gui.add_dropdown("What", ["demo", "template", "model"], initial_value="demo")
        gui_item = gui.add_dropdown("Item", ["(none yet)"])
        gui_refresh = gui.add_button("Refresh list")
        gui_show = gui.add_button("Show")
    with gui.add_folder("Teach"):
        gui_status = gui.add_markdown("")  # first, so what a button says is never below the fold
        gui_lock = gui.add_markdown("")
        gui_arm = gui.add_dropdown("Arm", list(ARMS), initial_value="left")
        gui_record = gui.add_checkbox("Record (50 Hz)", False)
        gui_practice = gui.add_checkbox(
            "Practice (nothing is stored)",
            False,
            hint="rehearse: Record and Capture show what they would keep, and keep nothing",
        )
        gui_hand = gui.add_button("Hand to the cube")
        gui_capture = gui.add_button("Capture target")
        gui_cube = gui.add_button("Cube at random")
        gui_grasp = gui.add_button("Grasp (closed loop)")
        gui_regions = gui.add_button("Decision regions")
        gui_map = gui.add_button("Bench map + teach here next")
        gui_cube_next = gui.add_button("Cube at suggestion")
        gui_clear = gui.add_button("Clear overlays")
    teaching_controls = (gui_record, gui_hand, gui_capture, gui_cube, gui_grasp, gui_cube_next)
    gizmo = client.scene.add_transform_controls(
        "/hand_gizmo",
        scale=0.12,
        disable_rotations=True,
        position=grasp_path("left", view.arm_posture("left")[None])[0],  # on the hand from the start
    )

    def place_gizmo() -> None:
        arm = gui_arm.value
        gizmo.position = grasp_path(arm, view.arm_posture(arm)[None])[0]

    def say(text: str) -> None:
        gui_status.content = text

    def refresh() -> None:
        """The controls as the view's state allows them: locked while the twin follows, Record
        ticked only in the tab whose recording runs."""
        lock = view.locked_by_twin()
        with view.lock:
            recording = view.recording
        for control in teaching_controls:
            control.disabled = lock is not None
        gui_record.disabled = lock is not None or (recording is not None and recording.owner != me)
        mine = recording is not None and recording.owner == me
        if gui_record.value != mine:
            gui_record.value = mine  # type: ignore[misc]  # viser: setter apart from getter
        gizmo.visible = lock is None
        if lock is not None:
            gui_lock.content = f"**Locked:** {lock}."
        elif recording is not None and not mine:
            gui_lock.content = f"**{recording.owner} is recording** the {recording.arm} arm."
        else:
            gui_lock.content = ""

    def refused(event) -> bool:
        """Whether this tab may not teach now; if so, it is told why."""
        if access.denies(event):
            return True
        lock = view.locked_by_twin()
        if lock is not None:
            say(lock)
        return lock is not None

    @gizmo.on_update
    def _(event) -> None:
        if refused(event):
            place_gizmo()
            return
        arm = gui_arm.value
        result = styled_reach(view, arm, np.asarray(gizmo.position) - TORSO)
        if result.position_error < 0.02:  # follow as far as the arm reaches; limits are kept by the IK
            view.move_arm_towards(arm, result.q, me)
        else:
            say(f"out of reach: {1000 * result.position_error:.0f} mm short")

    @gui_arm.on_update
    def _(_) -> None:
        place_gizmo()

    @gui_record.on_update
    def _(event) -> None:
        with view.lock:
            mine = view.recording is not None and view.recording.owner == me
        if gui_record.value == mine:  # the control was put back: nothing to do
            return
        if refused(event):
            refresh()
            return
        if gui_record.value:
            try:
                view.start_recording(gui_arm.value, me, access.principal_of(client.client_id))
            except Conflict as error:
                say(str(error))
                refresh()
                return
            say("recording…")
            return
        try:
            recording = view.stop_recording(me)
            if gui_practice.value:
                say(rehearsed(view, recording))
                return
            with sessions() as session:
                demo_id = save_view_recording(session, recording)
                demo = session.get(Demo, demo_id)
                say(f"saved demo {demo_id} ({demo.sample_count} samples at 50 Hz, holds trimmed) {demo.notes}")
        except (FormatError, Invalid, Conflict) as error:
            say(str(error))

    def refuse_teleport_while_recording(what: str) -> bool:
        with view.lock:
            recording = view.recording is not None
        if recording:
            say(f"{what} puts the arm there at once: not while recording (drag the hand instead, or stop first)")
        return recording

    @gui_hand.on_click
    def _(event) -> None:
        if refused(event) or refuse_teleport_while_recording("Hand to the cube"):
            return
        miss = hand_to_cube(view, gui_arm.value)
        place_gizmo()
        say(f"the {gui_arm.value} hand is {1000 * miss:.1f} mm from the mark: capture the target, or adjust")

    def capture(arm: Arm, allow_duplicate: bool = False) -> None:
        with sessions() as session:
            by = access.principal_of(client.client_id)
            if gui_practice.value:
                capture_sighting(view, holder, arm)
                say("practice: the hand is on the mark and the camera sees it; a capture would keep a target here")
                return
            say(f"saved target {capture_target(view, session, artifacts, holder, arm, by, allow_duplicate)}")

    def ask_before_duplicate(arm: Arm, reason: str) -> None:
        with client.gui.add_modal("Make another target here?") as modal:
            client.gui.add_markdown(reason)
            gui_anyway = client.gui.add_button("Make a second target anyway")
            gui_cancel = client.gui.add_button("Cancel")

        @gui_anyway.on_click
        def _(event) -> None:
            modal.close()
            if refused(event):
                return
            try:
                capture(arm, allow_duplicate=True)
            except (ValueError, Conflict) as error:
                say(str(error))

        @gui_cancel.on_click
        def _(_) -> None:
            modal.close()
            say("nothing stored")

    @gui_capture.on_click
    def _(event) -> None:
        if refused(event):
            return
        arm = gui_arm.value
        try:
            capture(arm)
        except ValueError as error:
            say(str(error))
        except Conflict as error:
            say(str(error))
            if error.code == "duplicate_target":
                ask_before_duplicate(arm, str(error))

    @gui_clear.on_click
    def _(event) -> None:
        if access.denies(event):
            return
        view.clear_overlays()
        say("bench maps and decision regions cleared")

    @gui_cube.on_click
    def _(event) -> None:
        if refused(event):
            return
        x, y = off_grid_placements(1, rng)[0]
        move_cube(view, float(x), float(y))
        say(f"cube at x {1000 * x:.0f} mm, y {1000 * y:.0f} mm ({wb.arm_for_side(y)} side), marked in red")

    @gui_grasp.on_click
    def _(event) -> None:
        if refused(event) or refuse_teleport_while_recording("Grasp (closed loop)"):
            return
        try:
            with sessions() as session:
                result = grasp(view, session, artifacts, holder, rng)
            say(
                f"{'reached' if result['success'] else 'missed'} with the {result['chosen_arm']} arm: "
                f"{result['distance_mm'] or float('nan'):.1f} mm {result['note']} ({result['models']})"
            )
        except NoModel as error:
            say(str(error))

    @gui_regions.on_click
    def _(_) -> None:
        try:
            with sessions() as session:
                counts = show_regions(view, session, artifacts)
            say(
                f"SVM #{counts['model_id']} for these head angles: blue = left arm ({counts['left']} points), "
                f"orange = right arm ({counts['right']}); diamonds: its training observations"
            )
        except (NoModel, ValueError) as error:
            say(str(error))

    @gui_map.on_click
    def _(_) -> None:
        try:
            with sessions() as session:
                say(show_bench_map(view, session, artifacts, gui_arm.value))
        except (NoModel, Conflict) as error:
            say(str(error))

    @gui_cube_next.on_click
    def _(event) -> None:
        if refused(event):
            return
        try:
            with sessions() as session:
                _, suggestions = coverage.suggest_for_arm(session, artifacts, gui_arm.value, 1)
        except (NoModel, Conflict) as error:
            say(str(error))
            return
        if not suggestions:
            say("no placement to suggest: the map is all taught")
            return
        move_cube(view, suggestions[0]["x"], suggestions[0]["y"])
        say(f"cube at ({view.cube_xy[0]:.3f}, {view.cube_xy[1]:.3f}) m: teach a grasp here")

    def refresh_items() -> None:
        with sessions() as session:
            gui_item.options = tuple(item_labels(session, gui_kind.value)) or ("(none yet)",)

    gui_kind.on_update(lambda _: refresh_items())
    gui_refresh.on_click(lambda _: refresh_items())

    @gui_show.on_click
    def _(_) -> None:
        label = gui_item.value
        if not label.startswith("#"):
            say("nothing to show yet")
            return
        item_id = int(label[1:].split(" ")[0])
        try:
            with sessions() as session:
                if gui_kind.value == "demo":
                    shown = demo_shown(session, item_id)
                elif gui_kind.value == "template":
                    shown = template_shown(session, item_id)
                else:
                    shown = model_shown(session, artifacts, item_id, 20, rng)
            view.show(shown)
        except (LookupError, Conflict, ValueError) as error:
            say(str(error))

    refresh_items()
    place_gizmo()
    refresh()
    return refresh


def item_labels(session: Session, kind: str, limit: int = 200) -> list[str]:
    """Dropdown labels "#id …" for the newest demos, templates or generator models."""
    if kind == "demo":
        demos = session.scalars(select(Demo).order_by(Demo.id.desc()).limit(limit))
        return [f"#{d.id} {d.arm} {d.status} {d.source}" for d in demos]
    if kind == "template":
        templates = session.scalars(select(Template).order_by(Template.id.desc()).limit(limit))
        return [f"#{t.id} {t.arm} {t.method}" for t in templates]
    models = session.scalars(select(Model).where(Model.arm.is_not(None)).order_by(Model.id.desc()).limit(limit))
    return [f"#{m.id} {m.kind} {m.arm}" for m in models]


def move_cube(view: TeachView, x: float, y: float) -> dict:
    """Put the cube at ``(x, y)`` on the bench (torso frame, metres); Invalid off the bench,
    Conflict ``twin_following`` while the view follows a robot (its bench is the real one)."""
    view.check_teachable()
    half = wb.CUBE_SIZE / 2
    if not (wb.BENCH_X_RANGE[0] + half <= x <= wb.BENCH_X_RANGE[1] - half) or not (
        wb.BENCH_Y_RANGE[0] + half <= y <= wb.BENCH_Y_RANGE[1] - half
    ):
        raise Invalid(
            f"cube at ({x:.3f}, {y:.3f}) m is off the bench: x in {wb.BENCH_X_RANGE}, y in {wb.BENCH_Y_RANGE}"
        )
    view.cube_xy = np.array([x, y], float)
    place_cube(view.server, view.cube_xy)
    return {"x": x, "y": y}


def show_bench_map(view: TeachView, session: Session, artifacts: ArtifactStore, arm: Arm) -> str:
    """The bench map of the generator predict serves for the arm, on the bench, with its three
    "teach here next" flags."""
    model = serving_row(session, arm)
    bench_map = coverage.bench_map_of(artifacts, model)
    suggestions = coverage.suggest_for_model(session, artifacts, model, 3)["data"]
    view.show_bench_map(bench_map, suggestions)
    return (
        f"model {model.id} ({arm}): median {np.median(bench_map.error_mm):.1f} mm over "
        f"{len(bench_map.xy)} placements; red flags: teach here next"
    )


def show_regions(view: TeachView, session: Session, artifacts: ArtifactStore) -> dict:
    """The serving SVM's regions on the bench for the current head angles, with its training points."""
    selector, row = serving_selector(session, artifacts)
    counts = view.show_decision_regions(selector)
    now = DataSnapshot.now(session)
    datas = [now.arm_data(arm) for arm in ARMS]
    points = np.concatenate([observation_features(d.observations, "bench", d.camera) for d in datas])
    labels = np.concatenate([np.full(len(d.observations), i) for i, d in enumerate(datas)])
    view.show_training_points(points, labels)
    return {**counts, "model_id": row.id}
