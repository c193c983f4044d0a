import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.evaluation.closed_loop import grasp_once, off_grid_placements, rate_table
from server.evaluation.evaluate import end_effector_errors_mm, mean_squared_jerk, summarise
from server.evaluation.models import SELECTOR_FILE, evaluate_models, load_directory
from server.evaluation.report import FIGURES, REPORT_SECTIONS, write_report
from server.learning.checkpoint import save_generator, save_hand_selector
from server.learning.pipeline import train_arm_generator, train_selector
from server.learning.policy import ArmPolicy
from server.learning.refine import taught_corrections
from server.learning.specs import GeneratorJob
from server.learning.template import average_template
from server.learning.training import TrainConfig
from server.learning.transform import transform_to_endpoints
from server.robot import workbench as wb
from server.robot.camera import pixel_to_plane, project
from server.robot.kinematics import rest_posture
from server.robot.robot_model import RobotModel
from server.sim.demonstrator import sample_head_angles, solve_grasp_postures
from server.sim.scene import Scene
from tests.conftest import side_placements
from tests.learning.factories import example_arm

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


def test_end_effector_error_is_zero_for_the_taught_posture_and_grows_with_distance():
    q = np.tile(rest_posture("left"), (3, 1))
    moved = q.copy()
    moved[1, 0] += 0.01
    moved[2, 0] += 0.1
    errors = end_effector_errors_mm("left", moved, q)
    assert errors[0] == 0 and 0 < errors[1] < errors[2]


@given(
    st.floats(0.0, 1e4),
    st.lists(st.integers(0, 8), min_size=1, max_size=40),
    st.sampled_from([0.0, 1e-16, 1e-13, 1e-9, 1e-3, 1.0]),
)
def test_any_errors_summarise_with_every_one_in_a_bin(base, steps, spacing):
    """Equal, nearly equal (a few floating-point steps apart: numpy cannot bin those) or spread."""
    errors = base + spacing * np.array(steps, float)
    summary = summarise(errors)
    counts, edges = summary["histogram"]["counts"], summary["histogram"]["edges"]
    assert sum(counts) == len(errors) and len(counts) == 20 and np.all(np.diff(edges) > 0)
    assert edges[0] <= errors.min() and errors.max() <= edges[-1] and summary["max"] == errors.max()


def test_jerk_of_a_straight_line_is_zero():
    line = np.linspace(np.zeros(5), np.ones(5), 25)[None]
    assert mean_squared_jerk(line)[0] < 1e-20


def test_off_grid_placements_stay_inside_the_hull_and_off_the_grid():
    points = off_grid_placements(50, np.random.default_rng(0))
    assert points[:, 0].min() >= wb.PLACEMENTS[:, 0].min() and points[:, 0].max() <= wb.PLACEMENTS[:, 0].max()
    assert np.linalg.norm(points[:, None] - wb.PLACEMENTS[None], axis=2).min() >= 0.01


class TaughtPosture:
    """A stand-in generator that knows the answer: the template re-targeted to the cube's J_T."""

    def __init__(self, arm, postures):
        data = example_arm(arm)
        self.template = average_template(data.demos, data.rates_hz)
        self.postures = postures
        self.config = None

    def generate(self, inputs):
        bench_xy = inputs[:, :2]
        placement = [int(np.argmin(np.linalg.norm(wb.PLACEMENTS - xy, axis=1))) for xy in bench_xy]
        ends = np.stack([self.postures[p] for p in placement])
        return transform_to_endpoints(self.template.mean, inputs[:, -5:].astype(float), ends)


def test_closed_loop_perceives_chooses_the_arm_and_reaches_the_cube(grasp_postures, scene):
    selector, _ = train_selector([example_arm("left"), example_arm("right")])
    policies = {
        arm: ArmPolicy(arm, TaughtPosture(arm, grasp_postures[arm]), "bench", 3.0)  # type: ignore[arg-type]
        for arm in ("left", "right")
    }
    rng = np.random.default_rng(0)
    outer = [side_placements("left")[-1], side_placements("right")[0], side_placements("left")[3]]
    trials = [
        grasp_once(scene, example_arm("left").camera, selector, policies, wb.PLACEMENTS[p], True, rng) for p in outer
    ]
    assert [t.chosen_arm for t in trials] == [t.expected_arm for t in trials] == ["left", "right", "left"]
    assert all(t.detected and t.distance_mm is not None for t in trials)
    assert all(t.success for t in trials), trials
    table = rate_table(trials)
    assert table["on_grid"]["overall"] == {"trials": 3, "successes": 3, "rate": 1.0, "wrong_arm": 0}


@pytest.fixture(scope="module")
def small_models(tmp_path_factory):
    out = tmp_path_factory.mktemp("models")
    config = TrainConfig(max_epochs=2, batch_size=256)
    for arm in ("left", "right"):
        for job in (GeneratorJob(rows=600), GeneratorJob(rows=600, source="original")):
            generator, meta = train_arm_generator(example_arm(arm), job, config)
            save_generator(out / f"{arm}-{job.kind}-{job.source}.pt", generator, meta)
    selector, meta = train_selector([example_arm("left"), example_arm("right")])
    save_hand_selector(out / SELECTOR_FILE, selector, meta)
    return out


def test_the_report_has_every_section_and_figure(small_models, tmp_path):
    datas = {arm: example_arm(arm) for arm in ("left", "right")}
    report = evaluate_models(*load_directory(small_models), datas, run_closed_loop=True, off_grid=2)
    written = write_report(report, tmp_path)
    assert set(written) == {"report.json", *(f"{name}.png" for name in FIGURES)}
    data = json.loads((tmp_path / "report.json").read_text())
    assert set(data) == set(REPORT_SECTIONS)
    assert len(data["models"]) == 4
    for model in data["models"]:
        assert set(model["end_effector_mm"]) >= {"mean", "median", "p90", "max", "histogram"}
        assert model["seen_grasps_mm"]["count"] == 10 * 5 * 5  # training grasps × observations × starts
        assert model["robustness"]["perturbed_mm"]["count"] == 5 * 1000
        assert len(model["per_step_rad"]) == 25
    assert set(data["comparisons"]["left"]) == {"gru augmented pixel", "gru original pixel"}
    assert np.array(data["hand_selector"]["cv_accuracy"]).shape == (5, 5)
    assert data["closed_loop"]["rates"]["on_grid"]["overall"]["trials"] == 24
    assert data["closed_loop"]["rates"]["off_grid"]["overall"]["trials"] == 2
    assert (tmp_path / "svm_regions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Every generator has a closed loop of its own (not the primary one's), none refines here.
    for model in data["models"]:
        own = model["closed_loop"]
        assert own["as_trained"]["on_grid"]["overall"]["trials"] == 24 and own["generator_alone"] is None


def test_a_refining_generator_is_also_run_alone_in_the_closed_loop_and_progress_ends_at_its_total(tmp_path):
    config = TrainConfig(max_epochs=2, batch_size=256)
    generator, meta = train_arm_generator(example_arm("left"), GeneratorJob(rows=600, refine=True), config)
    assert len(meta.grasp_offset) == 3 and meta.job.refine
    save_generator(tmp_path / "left-gru-refined.pt", generator, meta)
    selector, selector_meta = train_selector([example_arm("left"), example_arm("right")])
    save_hand_selector(tmp_path / SELECTOR_FILE, selector, selector_meta)
    steps = []
    datas = {arm: example_arm(arm) for arm in ("left", "right")}
    report = evaluate_models(*load_directory(tmp_path), datas, off_grid=1, progress=lambda *step: steps.append(step))
    (loop,) = report.loops.values()
    assert loop["generator_alone"] is not None and loop["generator_alone"]["on_grid"]["left"]["trials"] == 12
    assert loop["as_trained"]["on_grid"]["left"]["trials"] == 12
    assert steps[-1] == (1 + 2 * 25, 1 + 2 * 25)  # one evaluation, two loops of 24 + 1 placements
    assert [done for done, _ in steps] == sorted(done for done, _ in steps)


def test_models_whose_held_out_targets_are_missing_are_an_error(small_models):
    other = example_arm("left")
    moved = type(other)(
        other.arm, other.rates_hz, other.demos, other.targets + 0.01, other.observations, other.observation_target
    )
    with pytest.raises(ValueError, match="held-out targets are not in this data set"):
        datas = {"left": moved, "right": example_arm("right")}
        evaluate_models(*load_directory(small_models), datas, run_closed_loop=False)


def test_a_checkpoint_from_before_refinement_still_loads_and_does_not_refine():
    """Checkpoints written before grasp offsets, method descriptions and synthesis were recorded
    keep loading: those fields take their 'not there' values, and such a model acts unrefined."""
    from server.learning.specs import GeneratorMeta
    from tests.learning.factories import generator_meta

    old = generator_meta().model_dump(mode="json")
    for key in ("grasp_offset", "method", "synthesised_targets"):
        del old[key]
    meta = GeneratorMeta.model_validate(old)
    assert (meta.grasp_offset, meta.method, meta.synthesised_targets) == (None, {}, 0)


def test_on_a_robot_that_is_not_its_urdf_the_loop_misses_with_the_urdf_and_not_with_its_calibration():
    """The truth (a random robot) is what the scene simulates; the policies know only the taught
    postures (made on that robot) and their model of the robot: the URDF refines the final
    posture onto the URDF's idea of the mark; the robot's own model, or the URDF with the taught
    postures kept (refinement's taught corrections), grasp where the teacher did."""
    truth = RobotModel.random(2)
    placements = side_placements("left")
    postures = solve_grasp_postures("left", placements, truth)
    camera = example_arm("left").camera
    rng = np.random.default_rng(3)
    heads = np.array([sample_head_angles(rng, wb.PLACEMENTS[p], camera, truth) for p in postures])
    marks = np.array([wb.mark_centre(wb.PLACEMENTS[p]) for p in postures])
    uv, _ = project(camera, marks, heads[:, 0], heads[:, 1], truth)
    seen, _ = pixel_to_plane(camera, uv, heads[:, 0], heads[:, 1], wb.CUBE_TOP_Z)  # through the URDF's camera
    joints = np.stack(list(postures.values()))
    kept = taught_corrections("left", joints, seen[:, :2], np.zeros(3))
    generator = TaughtPosture("left", postures)
    selector, _ = train_selector([example_arm("left"), example_arm("right")])

    def policy(**how):
        return {"left": ArmPolicy("left", generator, "bench", 3.0, np.zeros(3), **how)}  # type: ignore[arg-type]

    outcomes = {}
    with Scene(truth) as scene:
        for name, policies in (
            ("urdf", policy()),
            ("calibrated", policy(robot=truth)),
            ("urdf, taught kept", policy(taught=kept)),
        ):
            trials = [
                grasp_once(scene, camera, selector, policies, wb.PLACEMENTS[p], True, np.random.default_rng(p))
                for p in placements[:3]
            ]
            assert all(t.chosen_arm == "left" and t.distance_mm is not None for t in trials), trials
            outcomes[name] = [t.distance_mm for t in trials]
    assert min(outcomes["urdf"]) > 4.0, outcomes
    assert max(outcomes["calibrated"]) < 1.5, outcomes
    # Kept, the taught posture's correction holds, but the URDF's camera puts each new view of the
    # cube a little elsewhere (its mount is off): a few times closer than the URDF alone.
    assert max(outcomes["urdf, taught kept"]) < min(outcomes["urdf"]) / 3, outcomes
