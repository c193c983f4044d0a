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
) -> None:
    """Run the web app: API and browser UI (http://HOST:PORT/)."""
    import uvicorn

    from server.app import create_app
    from server.config import Settings

    given = {"data_dir": data_dir, "host": host, "port": port, "example": example or None}
    settings = Settings(**{k: v for k, v in given.items() if v is not None})
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
