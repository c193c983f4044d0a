"""The ``teachbench`` command."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="teachbench: teach Pepper to grasp by demonstration.", no_args_is_help=True)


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
) -> None:
    """Write the synthetic demonstrator's example data set (24 placements, both arms)."""
    from server.example_data import write_example_data

    if width not in (320, 640):
        raise typer.BadParameter("width must be 320 or 640")
    manifest = write_example_data(out, seed, demo_format, demos_per_grasp, observations, (width, width * 3 // 4))
    typer.echo(
        f"wrote {manifest['demos']} demos, {manifest['targets']} targets, "
        f"{manifest['observations']} observations to {out}"
    )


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
) -> None:
    """Run the web app: API and browser UI (http://HOST:PORT/)."""
    import uvicorn

    from server.app import create_app
    from server.config import Settings

    given = {"data_dir": data_dir, "host": host, "port": port, "example": example or None, "viser_host": view_host}
    settings = Settings(**{k: v for k, v in given.items() if v is not None})
    # Open event streams would hold a graceful shutdown forever; after this many seconds they are cut.
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, timeout_graceful_shutdown=3)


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

    given = {"database_url": database_url, "data_dir": data_dir}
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
ArmOption = Annotated[str, typer.Option(help="left, right or both.")]
SeedOption = Annotated[int, typer.Option(help="Random seed (splits, starts, initial weights).")]


def _arm_datas(data_dir: Path | None, arm: str) -> dict:
    from server.example_data import BUNDLED_EXAMPLE_DIR
    from server.formats import FormatError, load_data_dir
    from server.learning.dataset import arm_data
    from server.robot.kinematics import ARMS

    arms = ARMS if arm == "both" else (arm,)
    if any(a not in ARMS for a in arms):
        raise typer.BadParameter(f"arm must be left, right or both, not {arm!r}")
    try:
        data = load_data_dir(data_dir or BUNDLED_EXAMPLE_DIR)
        return {a: arm_data(data, a) for a in arms}
    except (FormatError, ValueError) as error:
        raise typer.BadParameter(str(error)) from error


def _job_params(kind: str, given: dict) -> dict:
    """A job kind's validated parameters from the options given (None: not given, the job's
    default); a bad one is a usage error naming the option as the job names the parameter."""
    from server.formats import FormatError
    from server.jobs.kinds import validate_params

    try:
        return validate_params(kind, {k: v for k, v in given.items() if v is not None})
    except FormatError as error:
        raise typer.BadParameter(str(error).replace("params.", "--").replace("input_mode", "inputs")) from error


def _choice(value: str, allowed: tuple[str, ...], name: str) -> str:
    if value not in allowed:
        raise typer.BadParameter(f"{name} must be one of {', '.join(allowed)}, not {value!r}")
    return value


@app.command()
def augment(
    out: Annotated[Path, typer.Option(help="The .npz file to write (inputs, trajectories, target_index per arm).")],
    data_dir: DataDirOption = None,
    arm: ArmOption = "both",
    rows: Annotated[int | None, typer.Option(help="Trajectory sets per arm [the thesis's 150,528].")] = None,
    template: Annotated[str, typer.Option(help="Template: mean (resample + average) or dtw (align first).")] = "mean",
    inputs: Annotated[str, typer.Option(help="Observation inputs: pixel (Cx, Cy, Hp, Hy) or bench (x, y).")] = "pixel",
    seed: SeedOption = 0,
) -> None:
    """Build the transform-model training set: random starts (±0.2 rad) × every (J_T, observation),
    with an augment job's parameters (the same defaults and checks)."""
    import io

    import numpy as np

    from server.fileio import atomic_write
    from server.learning.dataset import training_set
    from server.learning.template import average_template

    given = {"arm": arm, "rows": rows, "template": template, "input_mode": inputs, "seed": seed}
    params = _job_params("augment", given)
    rows, template, inputs, seed = params["rows"], params["template"], params["input_mode"], params["seed"]
    arrays = {}
    for name, data in _arm_datas(data_dir, params["arm"]).items():
        mean = average_template(data.demos, data.rates_hz, method=template).mean  # type: ignore[arg-type]
        per_observation = -(-rows // len(data.observations))
        built = training_set(
            data,
            mean,
            inputs,
            "augmented",
            np.array([], int),
            per_observation,
            np.random.default_rng(seed),  # type: ignore[arg-type]
        )
        arrays |= {f"{name}_inputs": built.inputs, f"{name}_trajectories": built.trajectories}
        arrays[f"{name}_target_index"] = built.target_index
        arrays[f"{name}_template"] = mean
        typer.echo(f"{name}: {len(built.inputs):,} trajectory sets from {len(data.observations)} observations")
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write(out, buffer.getvalue())
    typer.echo(f"wrote {out}")


PRESET_DEFAULT = "[the preset's]"


@app.command()
def train(
    out: Annotated[Path, typer.Option(help="Directory for the model files ({arm}-{model}-{source}-{inputs}.pt).")],
    model: Annotated[
        str,
        typer.Option(
            help="A generator method (gru: the thesis's one-to-many GRU; gru-m2m, lstm, mdc, mlff, gmr, nsp, "
            "promp, dmp: see `teachbench study`) or svm (the hand selector)."
        ),
    ] = "gru",
    data_dir: DataDirOption = None,
    arm: ArmOption = "both",
    preset: Annotated[
        str,
        typer.Option(
            help="The values a train job starts from: teachbench (bench inputs, grasps synthesised every 10 mm, "
            "refined final posture, 30,000 rows, 12 epochs) or thesis (Gao's method as published)."
        ),
    ] = "teachbench",
    source: Annotated[
        str | None, typer.Option(help=f"augmented (transform model) or original (the demos only) {PRESET_DEFAULT}.")
    ] = None,
    inputs: Annotated[
        str | None, typer.Option(help=f"Observation inputs: pixel (Cx, Cy, Hp, Hy) or bench (x, y) {PRESET_DEFAULT}.")
    ] = None,
    template: Annotated[str | None, typer.Option(help=f"Template: mean or dtw {PRESET_DEFAULT}.")] = None,
    rows: Annotated[int | None, typer.Option(help=f"Augmented trajectory sets per arm {PRESET_DEFAULT}.")] = None,
    fold: Annotated[
        int | None, typer.Option(help="Which rotating 10% of the targets to hold out for testing [0].")
    ] = None,
    synthesise: Annotated[
        float | None,
        typer.Option(help=f"Spacing (mm) of grasps synthesised between the taught ones, 0: none {PRESET_DEFAULT}."),
    ] = None,
    refine: Annotated[
        bool | None,
        typer.Option("--refine/--no-refine", help=f"Refine the final posture onto the seen mark {PRESET_DEFAULT}."),
    ] = None,
    local_templates: Annotated[
        bool | None,
        typer.Option(
            "--local-templates/--no-local-templates",
            help=f"Shape each grasp's trajectories by its own demos {PRESET_DEFAULT}.",
        ),
    ] = None,
    epochs: Annotated[
        int | None, typer.Option(help=f"Most epochs (early stopping may end sooner) {PRESET_DEFAULT}.")
    ] = None,
    batch_size: Annotated[int | None, typer.Option(help=f"Mini-batch size {PRESET_DEFAULT}.")] = None,
    learning_rate: Annotated[float | None, typer.Option(help="Adam's learning rate [1e-3].")] = None,
    patience: Annotated[
        int | None, typer.Option(help="Epochs without validation improvement before stopping [4].")
    ] = None,
    max_minutes: Annotated[
        float | None, typer.Option(help="A safety net: stop after this long, keeping the best epoch [30].")
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (splits, starts, initial weights) [0].")] = None,
) -> None:
    """Train the trajectory generator per arm, or the hand selector (SVM, 10-fold CV over C and γ), with
    the parameters a train job takes (the same preset, defaults and checks): the same options give the
    same model here as from the web UI or the API."""
    from tqdm import tqdm

    from server.jobs.kinds import training_settings
    from server.learning.checkpoint import save_generator, save_hand_selector
    from server.learning.pipeline import train_arm_generator, train_selector

    given = {
        "model": model,
        "arm": arm,
        "preset": preset,
        "source": source,
        "input_mode": inputs,
        "template": template,
        "rows": rows,
        "fold": fold,
        "synthesise": synthesise,
        "refine": refine,
        "local_templates": local_templates,
        "epochs": epochs,
        "batch_size": batch_size,
        "learning_rate": learning_rate,
        "patience": patience,
        "max_minutes": max_minutes,
        "seed": seed,
    }
    params = _job_params("train", given)
    datas = _arm_datas(data_dir, "both" if model == "svm" else params["arm"])
    if model == "svm":
        selector, meta = train_selector(list(datas.values()), seed=params["seed"])
        save_hand_selector(out / "hand-selector.pkl", selector, meta)
        typer.echo(
            f"hand selector: {100 * selector.best_accuracy:.1f}% at C={selector.best_c:g}, γ={selector.best_gamma:g}"
        )
        return
    job, config = training_settings(params)
    for name, data in datas.items():
        with tqdm(total=config.max_epochs, desc=f"{name} {model}", unit="epoch") as bar:

            def show(report, bar=bar) -> None:
                bar.update(1)
                bar.set_postfix(train=f"{report.train_loss:.4f}", val=f"{report.validation_loss:.4f}")

            generator, meta = train_arm_generator(data, job, config, show)
        path = out / f"{name}-{model}-{job.source}-{job.input_mode}.pt"
        save_generator(path, generator, meta)
        typer.echo(f"{name}: {meta['training_rows']:,} rows, {len(meta['history'])} epochs → {path}")


@app.command()
def evaluate(
    models: Annotated[Path, typer.Option(help="Directory of model files written by `teachbench train`.")],
    out: Annotated[Path, typer.Option(help="Directory for report.json and the figures (PNG).")],
    data_dir: DataDirOption = None,
    off_grid: Annotated[
        int, typer.Option(help="Closed-loop trials off the grid (every grid placement runs once).")
    ] = 24,
    closed_loop: Annotated[bool, typer.Option(help="Run the closed loop in simulation (needs the SVM).")] = True,
    seed: SeedOption = 0,
) -> None:
    """Held-out errors, robustness, smoothness, limits, model comparisons and the simulated closed loop."""
    from tqdm import tqdm

    from server.learning.report import write_report
    from server.learning.study import evaluate_models, load_directory

    datas = _arm_datas(data_dir, "both")
    with tqdm(desc="evaluate", unit="step") as bar:

        def show(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        try:
            report = evaluate_models(*load_directory(models), datas, closed_loop, off_grid, seed, show)
        except ValueError as error:
            raise typer.BadParameter(str(error)) from error
    write_report(report, out)
    typer.echo(f"wrote {out / 'report.json'} and {len(list(out.glob('*.png')))} figures")


@app.command()
def study(
    data_dir: DataDirOption = None,
    kinds: Annotated[str, typer.Option(help="Comma-separated generator methods, or 'all'.")] = "all",
    folds: Annotated[int, typer.Option(help="How many of the rotating held-out folds (0: every fold).")] = 3,
    preset: Annotated[str, typer.Option(help="teachbench or thesis: the data and input settings for all.")] = (
        "teachbench"
    ),
    off_grid: Annotated[int, typer.Option(help="Closed-loop trials off the grid per method (-1: no loop).")] = 24,
    seed: SeedOption = 0,
    ray: Annotated[
        str | None,
        typer.Option(
            envvar="TEACHBENCH_RAY_ADDRESS",
            help="Run each configuration as a task on this Ray cluster ('auto': the local one); "
            "the generator alone is measured (no closed loop).",
        ),
    ] = None,
    seeds: Annotated[int, typer.Option(min=1, help="Seeds per configuration (with --ray).")] = 1,
) -> None:
    """Every generator method on the same data and held-out folds, evaluated by the same report:
    one table per arm (held-out error, between placements, robustness, jerk, closed loop, time)."""
    from server.jobs.kinds import PRESETS, training_settings, validate_params
    from server.learning.methods import METHODS
    from server.learning.pipeline import held_out_folds
    from server.learning.study import compare_methods, method_table

    _choice(preset, tuple(PRESETS), "--preset")
    chosen = list(METHODS) if kinds == "all" else [k.strip() for k in kinds.split(",")]
    for kind in chosen:
        _choice(kind, tuple(METHODS), "--kinds")
    job, config = training_settings(validate_params("train", {"preset": preset, "seed": seed}))
    datas = _arm_datas(data_dir, "both")
    available = min(len(held_out_folds(d, job.test_fraction, job.seed)) for d in datas.values())
    fold_ids = list(range(available if folds <= 0 else min(folds, available)))
    if ray is None:
        results = compare_methods(datas, chosen, fold_ids, job, config, off_grid, say=typer.echo)
        typer.echo("\n".join(method_table(results)))
        return
    from server.jobs.study import configurations, run_study
    from server.learning.study import results_by_method

    todo = configurations(chosen, tuple(datas), len(fold_ids), seeds)

    def settings(c):
        return training_settings(
            validate_params("train", {"preset": preset, "model": c.kind, "fold": c.fold, "seed": c.seed})
        )

    def show(row: dict) -> None:
        typer.echo(f"{row['kind']} {row['arm']} fold {row['fold']} seed {row['seed']}: {row['status']}")

    rows, wall = run_study(datas, todo, settings, ray, show, lambda: None)
    typer.echo("\n".join(method_table(results_by_method(rows))))
    typer.echo(f"{len(todo)} configurations on Ray at {ray} in {wall:.0f} s")


ServerDataOption = Annotated[
    Path, typer.Option(help="The server's data directory (its database, TEACHBENCH_DATABASE_URL if set).")
]


def _server(data_dir: Path):
    """The server's sessions and artefacts, as ``serve`` would open them."""
    from server.config import Settings
    from storage.artifacts import open_artifacts
    from storage.db import make_engine, session_factory, upgrade

    data_dir.mkdir(parents=True, exist_ok=True)
    settings = Settings(data_dir=data_dir)
    engine = make_engine(settings.db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    return sessions, open_artifacts(settings.artifact_store, settings.db_url, settings.artifacts_dir, sessions)


@app.command("export")
def export_command(
    out: Annotated[Path, typer.Option(help="The file to write (.zip, or .hdf5 for robomimic, .mcap for MCAP).")],
    format: Annotated[
        str,
        typer.Option(
            help="lerobot (a zipped LeRobot v3.0 dataset), robomimic (HDF5), mcap (for Foxglove), "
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
    from server.domain.demos import export_demos
    from server.exchange.files import EXPORT_FORMATS
    from server.fileio import atomic_write
    from server.formats import FormatError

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

    from server.domain.data_dirs import import_data_dir, is_data_dir
    from server.domain.demos import import_demo_files
    from server.domain.errors import Conflict
    from server.formats import FormatError

    if path.is_dir() and not (path / "meta" / "info.json").is_file() and is_data_dir(path):
        sessions, artifacts = _server(data_dir)
        with sessions() as session:
            try:
                demos, targets = import_data_dir(session, artifacts, path, allow_duplicates)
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
            rows = import_demo_files(session, [(name, data)], allow_duplicates)
        except (FormatError, Conflict) as error:
            raise typer.BadParameter(str(error)) from error
    typer.echo(f"imported {len(rows)} demos (ids {rows[0].id}–{rows[-1].id})")


@app.command("virtual-pepper")
def virtual_pepper(
    listen: Annotated[str, typer.Option(help="libqi endpoint to serve NAOqi on.")] = "tcp://127.0.0.1:9559",
    teacher: Annotated[bool, typer.Option(help="Guide an arm whenever it is made compliant (scripted hand).")] = True,
) -> None:
    """A simulated Pepper serving ALMotion, ALMemory and ALVideoDevice over libqi (for the bridge)."""
    import threading

    from server.robot.virtual_pepper import guide_when_compliant, serve

    session, state, hand = serve(listen)
    stop = threading.Event()
    if teacher:
        threading.Thread(target=guide_when_compliant, args=(state, hand, stop), daemon=True).start()
    typer.echo(f"virtual Pepper on {listen} (Ctrl-C to stop)")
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
    robot: Annotated[str, typer.Option(help="The robot's NAOqi endpoint, e.g. tcp://192.168.1.10:9559.")],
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

    from server.bridge import Bridge, BridgeError, connect_robot

    _choice(arm, ("left", "right"), "--arm")
    link = Bridge(connect_robot(robot), server, token or os.environ.get("TEACHBENCH_TOKEN"), outbox)
    try:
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
