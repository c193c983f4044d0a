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


def main() -> None:
    app()


if __name__ == "__main__":
    main()
