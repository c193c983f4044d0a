"""The ``teachbench`` command."""

from __future__ import annotations

import functools
import inspect
import json
import re
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, get_origin

if TYPE_CHECKING:
    from server.robot.kinematics import Arm

import typer

app = typer.Typer(
    help="teachbench: teach Pepper to grasp by demonstration.", no_args_is_help=True, rich_markup_mode=None
)


@app.callback()
def teachbench() -> None:
    """teachbench: teach Pepper to grasp by demonstration, and review what it learned."""


@app.command("example-data")
def example_data(
    out: Annotated[Path, typer.Option(help="Directory to write demos/, targets/, images/ and manifest.json to.")],
    seed: Annotated[int, typer.Option(help="Random seed: the same seed gives the same files.")] = 0,
    demo_format: Annotated[str, typer.Option("--format", help="Demo file format: csv or json.")] = "csv",
    demos_per_grasp: Annotated[int, typer.Option(help="Kinesthetic demos per placement.")] = 4,
    observations: Annotated[int, typer.Option(help="Camera observations per target.")] = 5,
    width: Annotated[int, typer.Option(help="Camera image width: 320 (default) or 640.")] = 320,
    robot_errors: RobotErrorsOption = "none",
) -> None:
    """Write the synthetic demonstrator's example data set (24 placements, both arms)."""
    from server.sim.example_data import write_example_data

    if width not in (320, 640):
        raise typer.BadParameter("width must be 320 or 640")
    truth = _robot_truth(robot_errors)
    seed_of_truth = None if truth.is_urdf else int(robot_errors)
    resolution = (width, width * 3 // 4)
    manifest = write_example_data(
        out, seed, demo_format, demos_per_grasp, observations, resolution, truth, seed_of_truth
    )
    robot = "the URDF-exact robot" if truth.is_urdf else f"a robot with errors (seed {robot_errors})"
    typer.echo(
        f"wrote {manifest['demos']} demos, {manifest['targets']} targets, "
        f"{manifest['observations']} observations to {out}, taught on {robot}"
    )


RobotErrorsOption = Annotated[
    str,
    typer.Option(
        help="The simulated robot's truth: none (exactly its URDF) or a seed drawing encoder offsets "
        "(±0.035 rad), link lengths (±5 mm), camera mount (±0.035 rad) and focal length (±2 %)."
    ),
]


def _robot_truth(choice: str):
    from server.robot.robot_model import robot_errors

    try:
        return robot_errors(choice)
    except ValueError as error:
        raise typer.BadParameter(str(error)) from error


@app.command()
def serve(
    data_dir: Annotated[
        Path | None, typer.Option(help="Where teachbench keeps its data [env TEACHBENCH_DATA_DIR; data].")
    ] = None,
    host: Annotated[str | None, typer.Option(help="Address to listen on [TEACHBENCH_HOST; 127.0.0.1].")] = None,
    port: Annotated[int | None, typer.Option(help="HTTP port of the API and web UI [TEACHBENCH_PORT; 8000].")] = None,
    example: Annotated[bool, typer.Option(help="Serve the bundled example data set.")] = False,
    view_host: Annotated[
        str | None, typer.Option(help="Address of the 3D view [TEACHBENCH_VISER_HOST; 127.0.0.1], apart from --host.")
    ] = None,
    robot_errors: Annotated[
        str | None,
        typer.Option(
            help="The simulated robot's truth [TEACHBENCH_ROBOT_ERRORS; none]: none or a seed (see example-data); "
            "with --example, the example data is taught on that robot."
        ),
    ] = None,
    processes: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=64,
            help="Processes answering the API on the port [one per CPU core, at most 4]; with more than one, "
            "the 3D view, the robot link and the job runner have a process of their own beside them.",
        ),
    ] = None,
    access_log: Annotated[bool, typer.Option(help="Log every request to the terminal.")] = False,
) -> None:
    """Run the web app: API and browser UI (http://HOST:PORT/)."""
    import os

    import uvicorn

    from server.app import create_app
    from server.config import Settings
    from server.processes import serve_in_processes

    given: dict[str, Any] = {
        "data_dir": data_dir,
        "host": host,
        "port": port,
        "example": example or None,
        "viser_host": view_host,
    }
    if robot_errors is not None:
        _robot_truth(robot_errors)
        os.environ["TEACHBENCH_ROBOT_ERRORS"] = robot_errors  # the job workers' processes simulate it too
        given["robot_errors"] = robot_errors
    settings = Settings(**{k: v for k, v in given.items() if v is not None})
    count = processes or min(4, os.cpu_count() or 1)
    if count > 1:
        serve_in_processes(settings, count, access_log)
        return
    # Open event streams would hold a graceful shutdown forever; after this many seconds they are cut.
    app = create_app(settings)
    uvicorn.run(app, host=settings.host, port=settings.port, timeout_graceful_shutdown=3, access_log=access_log)


@app.command()
def worker(
    database_url: Annotated[
        str | None, typer.Option(help="The shared database [TEACHBENCH_DATABASE_URL], e.g. postgresql+psycopg://…")
    ] = None,
    data_dir: Annotated[
        Path | None, typer.Option(help="This machine's artefact cache and scratch [TEACHBENCH_DATA_DIR; data].")
    ] = None,
    processes: Annotated[int, typer.Option(min=1, help="Worker processes on this machine.")] = 1,
) -> None:
    """Run job workers against the server's database, on this or another machine (the GPU box):
    they claim queued jobs and store what they make in the database, for the server to serve."""
    from server.config import Settings
    from server.jobs.runner import run_workers

    given: dict[str, Any] = {"database_url": database_url, "data_dir": data_dir}
    settings = Settings(**{k: v for k, v in given.items() if v is not None})
    if settings.database_url is None:
        raise typer.BadParameter("give the server's database: --database-url or TEACHBENCH_DATABASE_URL")
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    run_workers(
        settings.db_url, str(settings.artifacts_dir), settings.artifact_store, processes, settings.worker_silent_s
    )


DataDirOption = Annotated[
    Path | None, typer.Option(help="A data directory in the example-data layout [the bundled example data].")
]


def _arm_datas(data_dir: Path | None, arms: tuple[Arm, ...]) -> dict:
    from server.core.records import FormatError, load_data_dir
    from server.learning.dataset import arm_data
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    try:
        data = load_data_dir(data_dir or BUNDLED_EXAMPLE_DIR)
        return {a: arm_data(data, a) for a in arms}
    except (FormatError, ValueError) as error:
        raise typer.BadParameter(str(error)) from error


def _planned_datas(data_dir: Path | None, arms: tuple[Arm, ...], params: Any) -> dict:
    """The arms' data with the robot model training plans with, as a job chooses it: with
    ``robot_model`` calibrated, a calibration fitted to the directory's targets (every arm with
    enough of them); the URDF when there are too few, or with ``robot_model`` urdf."""
    from dataclasses import replace

    from server.learning.calibration import MIN_TARGETS_PER_ARM, ArmTargets, calibrate
    from server.robot.kinematics import ARMS

    datas = _arm_datas(data_dir, arms)
    if params.robot_model == "urdf":
        return datas
    taught = {**datas, **_arm_datas(data_dir, tuple(a for a in ARMS if a not in datas))}
    sets = [
        ArmTargets(d.arm, d.targets, d.observations, d.observation_target)
        for d in taught.values()
        if len(d.targets) >= MIN_TARGETS_PER_ARM
    ]
    if not sets:
        typer.echo(f"planning with the URDF: no arm has {MIN_TARGETS_PER_ARM} targets to calibrate from")
        return datas
    robot = calibrate(sets, leave_one_out=False).robot
    typer.echo(f"planning with a calibration from {sum(len(s.joints) for s in sets)} targets")
    return {arm: replace(d, robot=robot) for arm, d in datas.items()}


def job_options(kind: str, leave_out: tuple[str, ...] = ()) -> Callable:
    """The decorated command takes each parameter of a ``kind`` job as an option (its name, help,
    and the job's default and checks: its params model in the registry) and gets them validated as
    ``params``."""
    from server.jobs.kinds import job_kind
    from server.jobs.params import PRESETS

    model = job_kind(kind).params
    names = [name for name in model.model_fields if name not in leave_out]

    def option(name: str) -> inspect.Parameter:
        field = model.model_fields[name]
        if "preset" in model.model_fields and name in PRESETS["teachbench"]:
            default = ", ".join(f"{preset} {values[name]}" for preset, values in PRESETS.items())
        else:
            default = field.get_default(call_default_factory=True)
            default = ",".join(map(str, default)) if isinstance(default, list) else default
        help = f"{field.description} [{default}]"
        if field.annotation is bool:
            flag = name.replace("_", "-")
            info = typer.Option(f"--{flag}/--no-{flag}", help=help, show_default=False)
            return inspect.Parameter(
                name, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=Annotated[bool | None, info]
            )
        kind_of = field.annotation if field.annotation in (int, float) else str
        if get_origin(field.annotation) is list:
            help = f"{field.description} Comma-separated, or 'all'. [{default}]"
        elif get_origin(field.annotation) is dict:
            help = f"{field.description} As JSON. [{json.dumps(default)}]"
        info = typer.Option(help=help, show_default=False)
        return inspect.Parameter(
            name, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=Annotated[kind_of | None, info]
        )

    def parse(name: str, value: Any) -> Any:
        field = model.model_fields[name]
        if value is not None and get_origin(field.annotation) is dict:
            try:
                return json.loads(value)
            except json.JSONDecodeError as error:
                raise typer.BadParameter(f"--{name.replace('_', '-')}: not JSON ({error})") from None
        if value is None or get_origin(field.annotation) is not list:
            return value
        items = model.model_json_schema()["properties"][name]["items"]
        if value == "all" and "enum" in items:
            return list(items["enum"])
        parts = [part.strip() for part in value.split(",") if part.strip()]
        if items.get("type") == "integer":
            try:
                return [int(part) for part in parts]
            except ValueError:
                raise typer.BadParameter(f"--{name.replace('_', '-')}: whole numbers, comma-separated") from None
        return parts

    def wrap(command: Callable) -> Callable:
        signature = inspect.signature(command, eval_str=True)
        own = [p for p in signature.parameters.values() if p.name != "params"]

        @functools.wraps(command)
        def run(**given: Any) -> Any:
            values = {name: parse(name, given.pop(name)) for name in names}
            return command(params=_job_params(kind, values), **given)

        run.__signature__ = signature.replace(parameters=[*own, *map(option, names)])  # type: ignore[attr-defined]
        return run

    return wrap


def _job_params(kind: str, given: dict):
    """A job kind's validated parameters from the options given (None: not given, the job's
    default); a bad one is a usage error naming the option."""
    from server.jobs.kinds import validate_params
    from server.jobs.params import InvalidParams

    try:
        return validate_params(kind, {k: v for k, v in given.items() if v is not None})
    except InvalidParams as error:
        message = re.sub(r"params\.(\w+)", lambda m: "--" + m.group(1).replace("_", "-"), str(error))
        raise typer.BadParameter(message) from error


def _check_data(kind: str, params, datas: dict) -> None:
    """The kind's own check against the data (usage errors naming the option)."""
    from server.jobs.kinds import job_kind
    from server.jobs.params import InvalidParams

    try:
        job_kind(kind).check(params, {arm: len(data.targets) for arm, data in datas.items()})
    except InvalidParams as error:
        raise typer.BadParameter(str(error).replace("params.", "--")) from error


def _choice(value: str, allowed: Iterable[str], name: str) -> str:
    if value not in allowed:
        raise typer.BadParameter(f"{name} must be one of {', '.join(allowed)}, not {value!r}")
    return value


def _arms(arm: str) -> tuple[Arm, ...]:
    from server.robot.kinematics import ARMS, as_arm

    return ARMS if arm == "both" else (as_arm(arm),)


@app.command()
@job_options("augment")
def augment(
    out: Annotated[Path, typer.Option(help="Directory for {arm}.npz (inputs, trajectories, target_index, template).")],
    params: Any,
    data_dir: DataDirOption = None,
) -> None:
    """Build the transform-model training set: random starts (±0.2 rad) × every (J_T, observation),
    with an augment job's parameters (the same defaults and checks, the same files)."""
    from server.core.files import atomic_write
    from server.jobs.kinds.augment import augmented_npz

    for arm, data in _arm_datas(data_dir, _arms(params.arm)).items():
        rows, contents = augmented_npz(data, params)
        atomic_write(out / f"{arm}.npz", contents)
        typer.echo(f"{arm}: {rows:,} trajectory sets from {len(data.observations)} observations → {out / arm}.npz")


@app.command()
@job_options("train")
def train(
    out: Annotated[Path, typer.Option(help="Directory for the model files ({arm}-{model}-{source}-{inputs}.npz).")],
    params: Any,
    data_dir: DataDirOption = None,
) -> None:
    """Train the trajectory generator per arm, or the hand selector (SVM, 10-fold CV over C and γ), with
    the parameters a train job takes (the same preset, defaults and checks): the same options give the
    same model here as from the web UI or the API."""
    from tqdm import tqdm

    from server.evaluation.models import SELECTOR_FILE
    from server.jobs.kinds.train import generator_file
    from server.learning.checkpoint import save_generator, save_hand_selector, state_fingerprint
    from server.learning.pipeline import train_arm_generators, train_selector

    svm = params.model == "svm"
    datas = _planned_datas(data_dir, _arms("both" if svm else params.arm), params)
    if svm:
        selector, selector_meta = train_selector(list(datas.values()), seed=params.seed, inputs=params.input_mode)
        save_hand_selector(out / SELECTOR_FILE, selector, selector_meta)
        typer.echo(
            f"hand selector: {100 * selector.best_accuracy:.1f}% at C={selector.best_c:g}, γ={selector.best_gamma:g}"
        )
        return
    _check_data("train", params, datas)
    job, config = params.training_settings(params.model, params.fold)
    bars: dict = {}

    def start(_: int, arm: str) -> None:
        bars[arm] = tqdm(total=config.max_epochs, desc=f"{arm} {params.model}", unit="epoch")

    def show(arm: str, report) -> None:
        bars[arm].update(1)
        bars[arm].set_postfix(train=f"{report.train_loss:.4f}", val=f"{report.validation_loss:.4f}")

    trained = train_arm_generators(datas, job, config, show, before_each=start)
    for bar in bars.values():
        bar.close()
    for name, (generator, meta) in trained.items():
        path = out / generator_file(name, job)
        save_generator(path, generator, meta)
        typer.echo(
            f"{name}: {meta.training_rows:,} rows, {len(meta.history)} epochs → {path} "
            f"(state {state_fingerprint(generator)[:12]})"
        )


@app.command()
@job_options("evaluate", leave_out=("model_ids",))
def evaluate(
    models: Annotated[Path, typer.Option(help="Directory of model files written by `teachbench train`.")],
    out: Annotated[Path, typer.Option(help="Directory for report.json and the figures (PNG).")],
    params: Any,
    data_dir: DataDirOption = None,
) -> None:
    """Held-out errors, robustness, smoothness, limits, model comparisons and the simulated closed loop."""
    from tqdm import tqdm

    from server.evaluation.models import evaluate_models, load_directory
    from server.evaluation.report import write_report

    datas = _arm_datas(data_dir, _arms("both"))
    with tqdm(desc="evaluate", unit="step") as bar:

        def show(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        try:
            found = load_directory(models)
            report = evaluate_models(*found, datas, params.closed_loop, params.off_grid, params.seed, show)
        except ValueError as error:
            raise typer.BadParameter(str(error)) from error
    write_report(report, out)
    typer.echo(f"wrote {out / 'report.json'} and {len(list(out.glob('*.png')))} figures")


RayOption = Annotated[
    str | None,
    typer.Option(
        envvar="TEACHBENCH_RAY_ADDRESS", help="Run each piece as a task on this Ray cluster ('auto': the local one)."
    ),
]
ProcessesOption = Annotated[int, typer.Option(min=1, help="Worker processes on this machine (without --ray).")]


def _study_datas(data_dir: Path | None, robot_errors: str):
    """Both arms' data and the simulated robot scores are measured on; without ``data_dir`` the
    example data, taught on that robot."""
    truth = _robot_truth(robot_errors)
    if data_dir is None and not truth.is_urdf:
        from server.config import Settings
        from server.sim.example_data import example_dir

        data_dir = example_dir(
            Settings(data_dir=Path(tempfile.mkdtemp(prefix="teachbench-")), robot_errors=robot_errors)
        )
    return _arm_datas(data_dir, _arms("both")), truth


@app.command()
@job_options("study")
def study(
    params: Any,
    data_dir: DataDirOption = None,
    ray: RayOption = None,
    processes: ProcessesOption = 1,
    robot_errors: RobotErrorsOption = "none",
) -> None:
    """Every generator method in --methods on the same data and held-out folds, each configuration
    (method × arm × fold × seed) trained and scored on its own, as a study job runs it: one table per
    arm (held-out error, between placements, robustness, jerk, closed loop, time) with intervals and
    significance groups, on the simulated robot --robot-errors."""
    from server.evaluation.executor import Where
    from server.evaluation.method_study import run_study

    datas, truth = _study_datas(data_dir, robot_errors)
    _check_data("study", params, datas)

    def show(row: dict) -> None:
        outcome = (
            f"held-out median {row['held_out_median_mm']:.1f} mm" if row["status"] == "succeeded" else row["error"]
        )
        typer.echo(f"{row['method']} {row['arm']} fold {row['fold']} seed {row['seed']}: {outcome}")

    result = run_study(datas, params, Where(processes, ray), show, lambda: None, truth)
    typer.echo("\n".join(result["table"]))
    typer.echo(f"{result['configurations']} configurations {result['executor']} in {result['wall_seconds']:.0f} s")


@app.command()
@job_options("curve")
def curve(
    params: Any,
    data_dir: DataDirOption = None,
    ray: RayOption = None,
    processes: ProcessesOption = 1,
    robot_errors: RobotErrorsOption = "none",
) -> None:
    """Data efficiency, as a curve job runs it: each method's error and closed loop after teaching
    --counts targets per arm, chosen by each of --strategies, on the simulated robot --robot-errors
    (the example data is then taught on that robot)."""
    from server.evaluation.curve import run_curve_study
    from server.evaluation.executor import Where

    datas, truth = _study_datas(data_dir, robot_errors)
    _check_data("curve", params, datas)
    result = run_curve_study(datas, params, truth, Where(processes, ray), _show_point, lambda: None)
    typer.echo("\n".join(result["table"]))
    typer.echo(f"{len(result['points'])} points {result['executor']} in {result['wall_seconds']:.0f} s")


@app.command()
def compare(
    first: Annotated[Path, typer.Argument(help="A directory of model files (`teachbench train --out`).")],
    second: Annotated[Path, typer.Argument(help="Another one, to compare with the first.")],
    data_dir: DataDirOption = None,
    batch: Annotated[int, typer.Option(min=1, help="Trials between looks at the data.")] = 12,
    budget: Annotated[int, typer.Option(min=1, help="Trials at most.")] = 120,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the trials' placements, views and starts.")] = 0,
    robot_errors: RobotErrorsOption = "none",
) -> None:
    """Two sets of models in the simulated closed loop on the same trials, in batches, until an
    exact McNemar test separates them (each look at α / looks) or the budget is spent; each
    directory's primary generator per arm acts, one hand selector (the first's, else trained on
    the data) picks the arm."""
    from server.evaluation.models import acting_policies, load_directory
    from server.evaluation.sequential import SequentialPlan, compare_until_separated
    from server.learning.pipeline import train_selector

    try:
        plan = SequentialPlan(batch, budget)
        (generators_a, selector), (generators_b, _) = load_directory(first), load_directory(second)
    except ValueError as error:
        raise typer.BadParameter(str(error)) from error
    datas = _arm_datas(data_dir, _arms("both"))
    if selector is None:
        selector = train_selector(list(datas.values()), seed=seed)[0]

    def show(look: dict) -> None:
        typer.echo(
            f"{look['trials']} trials: {first.name} {look['first_successes']}, {second.name} "
            f"{look['second_successes']} (only one: {look['only_first']} / {look['only_second']}), "
            f"p = {look['p']:.4f} (separated at ≤ {plan.alpha_per_look:.4f})"
        )

    camera = next(iter(datas.values())).camera
    result = compare_until_separated(
        selector,
        acting_policies(generators_a),
        acting_policies(generators_b),
        camera,
        plan,
        seed,
        _robot_truth(robot_errors),
        show,
    )
    winner = {"first": first.name, "second": second.name}.get(result["better"] or "")
    typer.echo(
        f"{winner} is better after {len(result['trials'])} trials"
        if winner
        else f"not separated within {budget} trials"
    )


def _show_point(point: dict) -> None:
    import numpy as np

    arms = "; ".join(
        f"{arm} {float(np.median(a['served_mm'])):.1f} mm served, loop {sum(loop)}/{len(loop)}"
        for arm, a in point["arms"].items()
        for loop in [a.get("loop", [])]
    )
    typer.echo(f"{point['method']} {point['strategy']} draw {point['draw']}, {point['count']} per arm: {arms}")


ServerDataOption = Annotated[
    Path, typer.Option(help="The server's data directory (its database, TEACHBENCH_DATABASE_URL if set).")
]


def _server(data_dir: Path):
    """The server's sessions and artefacts, as ``serve`` would open them."""
    from server.config import Settings
    from storage.artifacts import open_storage

    data_dir.mkdir(parents=True, exist_ok=True)
    settings = Settings(data_dir=data_dir)
    storage = open_storage(settings.db_url, settings.artifact_store, settings.artifacts_dir)
    return storage.sessions, storage.artifacts


@app.command("export")
def export_command(
    out: Annotated[Path, typer.Option(help="The file to write (.zip, or .hdf5 for robomimic, .mcap for MCAP).")],
    format: Annotated[
        str,
        typer.Option(
            help="lerobot (a zipped LeRobot v3.1 dataset; lerobot-v3.0 for readers before v3.1), "
            "robomimic (HDF5), mcap (for Foxglove), "
            "csv, json or npz (a zip of one teachbench file per demo)."
        ),
    ],
    data_dir: ServerDataOption = Path("data"),
    arm: Annotated[str | None, typer.Option(help="Only this arm's demos.")] = None,
    status: Annotated[str | None, typer.Option(help="Only demos with this status.")] = None,
    task: Annotated[str | None, typer.Option(help="Only demos of this task.")] = None,
    source: Annotated[str | None, typer.Option(help="Only demos from this source: sim, robot or upload.")] = None,
    tag: Annotated[str | None, typer.Option(help="Only demos with this tag.")] = None,
) -> None:
    """Demos from the server's database as one file in the field's formats (the Demos page's filters)."""
    from server.core.files import atomic_write
    from server.core.records import FormatError
    from server.domain.demos import export_demos
    from server.exchange.files import EXPORT_FORMATS

    _choice(format, EXPORT_FORMATS, "--format")
    sessions, artifacts = _server(data_dir)
    with sessions() as session:
        try:
            filters = {"arm": arm, "status": status, "task": task, "source": source, "tag": tag}
            data = export_demos(session, format, None, artifacts, **filters)
        except FormatError as error:
            raise typer.BadParameter(str(error)) from error
    atomic_write(out, data)
    typer.echo(f"wrote {out} ({len(data) / 1e6:.1f} MB)")


@app.command("import")
def import_command(
    path: Annotated[
        Path,
        typer.Argument(
            help="A demo file (.csv, .json, .npz), a robomimic .hdf5, an .mcap log, a zip of those "
            "or a zipped or unzipped LeRobot dataset."
        ),
    ],
    data_dir: ServerDataOption = Path("data"),
    allow_duplicates: Annotated[bool, typer.Option(help="Keep a motion that is already stored.")] = False,
) -> None:
    """Demos into the server's database; the format is told by the file's content (a directory
    with meta/info.json is a LeRobot dataset; one with demos/, targets/ or manifest.json a folder
    that ``example-data`` writes, imported with its targets and their images). All or nothing."""
    import io
    import zipfile

    from server.core.records import FormatError
    from server.core.roles import LOCAL_USER
    from server.domain.data_dirs import import_data_dir, is_data_dir
    from server.domain.demos import import_demo_files
    from server.domain.errors import Conflict

    if path.is_dir() and not (path / "meta" / "info.json").is_file() and is_data_dir(path):
        sessions, artifacts = _server(data_dir)
        with sessions() as session:
            try:
                demos, targets = import_data_dir(session, artifacts, path, LOCAL_USER, allow_duplicates)
            except (FormatError, Conflict) as error:
                raise typer.BadParameter(str(error)) from error
        observations = sum(len(t.observations) for t in targets)
        typer.echo(f"imported {len(demos)} demos and {len(targets)} targets ({observations} observations)")
        return
    if path.is_dir():
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            for member in sorted(path.rglob("*")):
                if member.is_file():
                    archive.write(member, member.relative_to(path).as_posix())
        name, data = f"{path.name}.zip", buffer.getvalue()
    else:
        name, data = path.name, path.read_bytes()
    with _server(data_dir)[0]() as session:
        try:
            rows = import_demo_files(session, [(name, data)], LOCAL_USER, allow_duplicates)  # the machine's own user
        except (FormatError, Conflict) as error:
            raise typer.BadParameter(str(error)) from error
    typer.echo(f"imported {len(rows)} demos (ids {rows[0].id}–{rows[-1].id})")


@app.command("virtual-pepper")
def virtual_pepper(
    listen: Annotated[
        str | None,
        typer.Option(
            help="Endpoint to serve on [default: tcp://127.0.0.1:9559; with --naoqi 2.9 tcps://127.0.0.1:9503]."
        ),
    ] = None,
    naoqi: Annotated[
        str, typer.Option(help="2.5: plain tcp://. 2.9: tcps:// with a self-signed certificate and a login.")
    ] = "2.5",
    user: Annotated[
        str, typer.Option(help="With --naoqi 2.9: the login's user (password: TEACHBENCH_ROBOT_PASSWORD).")
    ] = "nao",
    teacher: Annotated[bool, typer.Option(help="Guide an arm whenever it is made compliant (scripted hand).")] = True,
    refuse_compliance: Annotated[
        bool, typer.Option(help="Keep the arms stiff whatever is asked (a NAOqi 2.9 robot's safety reflexes).")
    ] = False,
    body_type: Annotated[str, typer.Option(help="RobotConfig/Body/Type: juliette (Pepper), or nao.")] = "juliette",
    execution_errors: Annotated[
        str,
        typer.Option(
            help="How its stiff arms miss their commands: none, or a seed drawing sag under gravity, backlash "
            "and a reflex speed limit (the robot's truth: what runs on it can learn)."
        ),
    ] = "none",
) -> None:
    """A simulated Pepper serving ALMotion, ALMemory and ALVideoDevice over libqi (for the bridge)."""
    import os
    import threading

    from server.robot.naoqi import ROBOT_PASSWORD_ENV, RobotLogin
    from server.sim.virtual_pepper import guide_when_compliant, serve

    _choice(naoqi, ("2.5", "2.9"), "--naoqi")
    listen = listen or ("tcps://127.0.0.1:9503" if naoqi == "2.9" else "tcp://127.0.0.1:9559")
    if listen.startswith("tcps://") != (naoqi == "2.9"):
        raise typer.BadParameter(
            f"NAOqi {naoqi} listens on {'tcps' if naoqi == '2.9' else 'tcp'}://", param_hint="--listen"
        )
    password = os.environ.get(ROBOT_PASSWORD_ENV, "nao")
    login = RobotLogin(user, password) if naoqi == "2.9" else None
    from server.sim.execution import execution_errors as draw_execution_errors

    try:
        execution = draw_execution_errors(execution_errors)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--execution-errors") from None
    session, state, hand = serve(
        listen, refuse_compliance=refuse_compliance, body_type=body_type, login=login, execution=execution
    )
    stop = threading.Event()
    if teacher:
        threading.Thread(target=guide_when_compliant, args=(state, hand, stop), daemon=True).start()
    said = f", login {user!r} (password from {ROBOT_PASSWORD_ENV}, else 'nao')" if login else ""
    typer.echo(f"virtual Pepper, NAOqi {naoqi}, on {listen}{said} (Ctrl-C to stop)")
    try:
        while True:
            stop.wait(1.0)
    except KeyboardInterrupt:
        stop.set()
        session.close()


BRIDGE_KEYS = """keys: [a] switch arm  [c] compliant on/off  [r] record start/stop  [t] capture target
      [p] predict + replay (asks first)  [s] stop replay  [q] quit"""


@app.command()
def bridge(
    robot: Annotated[
        str, typer.Option(help="The robot's endpoint: tcp://IP:9559 (NAOqi 2.5) or tcps://IP:9503 (NAOqi 2.9).")
    ],
    user: Annotated[
        str | None,
        typer.Option(help="NAOqi 2.9's login user; the password is read from TEACHBENCH_ROBOT_PASSWORD or asked for."),
    ] = None,
    insecure: Annotated[
        bool, typer.Option(help="Accept a robot certificate nobody vouches for (NAOqi 2.9 ships a self-signed one).")
    ] = False,
    server: Annotated[str, typer.Option(help="The teachbench server.")] = "http://127.0.0.1:8000",
    token: Annotated[str | None, typer.Option(help="Bearer token, if the server needs one [TEACHBENCH_TOKEN].")] = None,
    arm: Annotated[str, typer.Option(help="Arm to teach: left or right.")] = "left",
    outbox: Annotated[Path, typer.Option(help="Where unsent samples wait while the server is away.")] = Path(
        "bridge-outbox"
    ),
    record: Annotated[float | None, typer.Option(help="Record one demo of this many seconds, then exit.")] = None,
    capture: Annotated[bool, typer.Option(help="Capture one target record, then exit.")] = False,
    touch: Annotated[
        bool, typer.Option(help="Touching a hand's back starts/stops recording that arm (made compliant).")
    ] = True,
) -> None:
    """Record demos and targets on a Pepper and stream them to the server; replay predictions safely."""
    import os
    import threading
    import time

    import numpy as np

    from server.bridge import Bridge, BridgeError, connect_robot, robot_endpoint
    from server.robot.naoqi import ROBOT_PASSWORD_ENV, RobotLogin

    _choice(arm, ("left", "right"), "--arm")
    try:
        secure = robot_endpoint(robot)[0]
        login = None
        if secure or user:
            user = user or typer.prompt("NAOqi user")
            password = os.environ.get(ROBOT_PASSWORD_ENV) or typer.prompt(f"password of {user}", hide_input=True)
            login = RobotLogin(user, password)
        link = Bridge(
            connect_robot(robot, login=login, insecure=insecure),
            server,
            token or os.environ.get("TEACHBENCH_TOKEN"),
            outbox,
        )
    except BridgeError as error:
        typer.echo(f"refused: {error}", err=True)
        raise typer.Exit(1) from None
    try:
        facts = link.facts()
        facts.check_pepper()
        how = "TLS, certificate not checked (--insecure)" if insecure and secure else "TLS" if secure else "tcp"
        typer.echo(f"connected to {facts.name}: NAOqi {facts.naoqi} ({how})")
        if record is not None:
            link.set_compliant(arm, True)  # type: ignore[arg-type]
            link.start_recording(arm)  # type: ignore[arg-type]
            time.sleep(record)
            stats = link.stop_recording()
            link.set_compliant(arm, False)  # type: ignore[arg-type]
            typer.echo(
                f"demo {stats.demo_id}: {stats.samples} samples at {stats.achieved_hz:.2f} Hz, {stats.gaps} gaps"
            )
            return
        if capture:
            _capture(link, arm)
            return
        if touch:
            link.record_on_touch(typer.echo)
        typer.echo(BRIDGE_KEYS)
        compliant, stop_replay = False, threading.Event()
        for key in _keys():
            try:
                if key == "q":
                    break
                if key == "a":
                    arm = "right" if arm == "left" else "left"
                elif key == "c":
                    compliant = not compliant
                    link.set_compliant(arm, compliant)  # type: ignore[arg-type]
                elif key == "r" and not link.recording:
                    link.start_recording(arm)  # type: ignore[arg-type]
                elif key == "r":
                    stats = link.stop_recording()
                    typer.echo(
                        f"demo {stats.demo_id}: {stats.samples} samples, {stats.achieved_hz:.2f} Hz, {stats.gaps} gaps"
                    )
                elif key == "t":
                    _capture(link, arm)
                elif key == "p":
                    plan = link.predict()
                    typer.echo(f"{plan['arm']} arm, {plan['duration_s']:.1f} s, safety {plan['safety']}")
                    if typer.confirm("replay it on the robot?"):
                        stop_replay.clear()
                        args = (plan["arm"], np.array(plan["trajectory"]), plan["duration_s"], stop_replay)
                        threading.Thread(target=link.replay, args=args, daemon=True).start()
                elif key == "s":
                    stop_replay.set()
                typer.echo(f"[{arm} arm{', compliant' if compliant else ''}{', recording' if link.recording else ''}]")
            except BridgeError as error:
                typer.echo(f"refused: {error}", err=True)
    except BridgeError as error:
        typer.echo(f"refused: {error}", err=True)
        raise typer.Exit(1) from None
    finally:
        link.close()


def _capture(link, arm: str) -> None:
    """One target record; where the arm already has one there, say so and make it only if asked."""
    from server.bridge import BridgeError

    try:
        captured = link.capture_target(arm)
    except BridgeError as error:
        if error.status != 409 or not typer.confirm(f"{error}\nmake a second target here anyway?"):
            raise
        captured = link.capture_target(arm, allow_duplicate=True)
    typer.echo(f"target {captured['target']}")


def _keys():
    """Single key presses from the terminal (lines when stdin is not a terminal)."""
    import sys

    if not sys.stdin.isatty():
        for line in sys.stdin:
            yield line.strip()[:1]
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while True:
            yield sys.stdin.read(1)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
