"""The evaluation report: one JSON document and one PNG per figure of the thesis's chapter 5."""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from server.core.files import atomic_write
from server.evaluation.closed_loop import GraspTrial, rate_table, trial_dicts
from server.evaluation.coverage import teach_next
from server.evaluation.evaluate import BenchErrors, ModelEvaluation
from server.learning.hand_selector import FEATURES, HandSelector, decision_grid
from server.learning.specs import GeneratorMeta
from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane, project
from server.robot.kinematics import arm_joint_names, as_arm

REPORT_SECTIONS = ("models", "comparisons", "hand_selector", "closed_loop")

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _pyplot():
    """matplotlib's pyplot, headless (workers and CI have no display), imported where a figure is
    drawn: a process that only reads reports (an API process) has no use for it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    return matplotlib.pyplot


@dataclass
class EvaluatedModel:
    name: str
    meta: GeneratorMeta
    evaluation: ModelEvaluation

    @property
    def arm(self) -> str:
        return self.meta.arm

    @property
    def label(self) -> str:
        job = self.meta.job
        return f"{job.kind} {job.source} {job.input_mode}"


@dataclass
class Report:
    models: list[EvaluatedModel]
    selector: HandSelector | None
    selector_points: tuple[np.ndarray, np.ndarray] | None  # features (N,4), labels (N,)
    trials: list[GraspTrial] = field(default_factory=list)  # the primary generators' closed loop
    loops: dict[str, dict] = field(default_factory=dict)  # per model name: rate tables, as trained and alone

    def as_dict(self) -> dict:
        return {
            "models": [
                {
                    "name": m.name,
                    "arm": m.arm,
                    "label": m.label,
                    "job": asdict(m.meta.job),
                    "method": m.meta.method,
                    **m.evaluation.summary(),
                    "closed_loop": self.loops.get(m.name),
                }
                for m in self.models
            ],
            "comparisons": comparisons(self.models),
            "hand_selector": None if self.selector is None else self.selector.summary(),
            "closed_loop": {"rates": rate_table(self.trials), "trials": trial_dicts(self.trials)}
            if self.trials
            else None,
        }


def comparisons(models: list[EvaluatedModel]) -> dict:
    """Median held-out error and last-step joint error per (arm, model label), side by side."""
    out: dict = {}
    for m in models:
        out.setdefault(m.arm, {})[m.label] = {
            "median_mm": float(np.median(m.evaluation.errors_mm)),
            "seen_grasps_median_mm": float(np.median(m.evaluation.seen_errors_mm)),
            "p90_mm": float(np.percentile(m.evaluation.errors_mm, 90)),
            "last_step_rad": float(m.evaluation.per_step_rad[-1]),
            "bench_between_median_mm": float(np.median(m.evaluation.bench.between_mm)),
            "bench_between_p90_mm": float(np.percentile(m.evaluation.bench.between_mm, 90)),
        }
        if m.evaluation.refined_bench is not None and m.evaluation.refined_errors_mm is not None:
            out[m.arm][f"{m.label} refined"] = {
                "median_mm": float(np.median(m.evaluation.refined_errors_mm)),
                "bench_between_median_mm": float(np.median(m.evaluation.refined_bench.between_mm)),
                "bench_between_p90_mm": float(np.percentile(m.evaluation.refined_bench.between_mm, 90)),
            }
    return out


def write_report(report: Report, out_dir: Path) -> dict[str, str]:
    """``report.json`` and the figures into ``out_dir``; returns file name → sha256."""
    written = {"report.json": atomic_write(out_dir / "report.json", json.dumps(report.as_dict(), indent=1).encode())}
    for name, (_, make) in FIGURES.items():
        figure = make(report)
        if figure is None:
            continue
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
        _pyplot().close(figure)
        written[f"{name}.png"] = atomic_write(out_dir / f"{name}.png", buffer.getvalue())
    return written


def _by_arm(models: list[EvaluatedModel]) -> dict[str, list[EvaluatedModel]]:
    grouped: dict[str, list[EvaluatedModel]] = {}
    for m in models:
        grouped.setdefault(m.arm, []).append(m)
    return grouped


def _per_arm(grouped: dict[str, list[EvaluatedModel]], draw, title: str, **labels):
    """One panel per arm: ``draw(ax, models)`` then a title and axis labels; None if no models."""
    if not grouped:
        return None
    fig, axes = _pyplot().subplots(1, len(grouped), figsize=(5 * len(grouped), 3.5), squeeze=False)
    for ax, (arm, models) in zip(axes[0], grouped.items(), strict=True):
        draw(ax, models)
        ax.set(title=f"{arm} arm: {title}", **labels)
        ax.tick_params(axis="x", labelsize=7)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    return fig


def _figure_error_histograms(report: Report):
    def draw(ax, models):
        for m in models:
            median = np.median(m.evaluation.errors_mm)
            ax.hist(m.evaluation.errors_mm, bins=30, alpha=0.6, label=f"{m.label} (median {median:.1f})")

    return _per_arm(_by_arm(report.models), draw, "error on held-out grasps", xlabel="mm", ylabel="cases")


def _figure_box(report: Report, keep, title: str):
    grouped = {arm: [m for m in ms if keep(m)] for arm, ms in _by_arm(report.models).items()}

    def draw(ax, models):
        ax.boxplot([m.evaluation.errors_mm for m in models], tick_labels=[m.label for m in models], showfliers=False)

    return _per_arm(
        {arm: ms for arm, ms in grouped.items() if len(ms) > 1}, draw, title, ylabel="end-effector error (mm)"
    )


def _figure_augmented_vs_original(report: Report):
    return _figure_box(report, lambda m: m.meta.job.kind == "gru", "augmented vs original data")


def _figure_robustness(report: Report):
    def draw(ax, models):
        for m in models:
            ax.hist(m.evaluation.robust_errors_mm, bins=40, alpha=0.5, label=m.label)

    return _per_arm(_by_arm(report.models), draw, "starts perturbed ±0.2 rad", xlabel="mm", ylabel="starts")


def _figure_one_vs_many(report: Report):
    def draw(ax, models):
        for m in models:
            ax.plot(np.arange(1, len(m.evaluation.per_step_rad) + 1), m.evaluation.per_step_rad, label=m.label)

    return _per_arm(_by_arm(report.models), draw, "joint error per step", xlabel="step", ylabel="RMS error (rad)")


def _figure_generated_trajectories(report: Report):
    firsts = list({m.arm: m for m in reversed(report.models)}.values())
    if not firsts:
        return None
    fig, axes = _pyplot().subplots(len(firsts), 5, figsize=(15, 2.6 * len(firsts)), squeeze=False)
    for row, m in zip(axes, firsts, strict=True):
        steps = np.arange(m.evaluation.example.shape[1])
        for j, ax in enumerate(row):
            ax.plot(steps, m.evaluation.example[:, :, j].T, color="tab:blue", alpha=0.5, lw=0.8)
            ax.axhline(m.evaluation.example_taught[j], color="tab:red", ls="--", lw=1)
            ax.set_title(arm_joint_names(as_arm(m.arm))[j], fontsize=8)
            ax.set(xlabel="step", ylabel="rad" if j == 0 else None)
    fig.suptitle("20 trajectories from perturbed starts converging on the taught J_T (red)")
    return fig


def _figure_bench_error_map(report: Report):
    """Where on the bench each arm's model is good: the generator alone on a grid over the reachable
    bench (colour), with the placements it was taught and the three it asks to be taught next; and,
    where the model refines its final posture, the refined errors between the taught placements."""
    firsts = list({m.arm: m for m in reversed(report.models)}.values())
    if not firsts:
        return None
    panels: list[tuple[EvaluatedModel, BenchErrors | None]] = [(m, None) for m in firsts]
    panels += [(m, m.evaluation.refined_bench) for m in firsts if m.evaluation.refined_bench]
    # Laid out by matplotlib, titles on two lines: side by side, one-line titles ran into each other.
    fig, axes = _pyplot().subplots(
        1, len(panels), figsize=(4.5 * len(panels), 3.9), squeeze=False, layout="constrained"
    )
    for ax, (m, refined) in zip(axes[0], panels, strict=True):
        if refined is None:
            bench_map = m.evaluation.bench_map
            xy, mm = bench_map.xy, bench_map.error_mm
            title = f"{m.arm} arm, generator alone\nmedian {np.median(mm):.1f} mm"
            points = ax.scatter(xy[:, 1], xy[:, 0], c=mm, cmap="viridis_r", vmin=0, vmax=20, s=70, marker="s")
            taught = bench_map.taught_xy
            ax.scatter(taught[:, 1], taught[:, 0], marker="x", color="black", s=40, label="taught")
            nxt = np.array([[s["x"], s["y"]] for s in teach_next(bench_map, 3)]).reshape(-1, 2)
            ax.scatter(nxt[:, 1], nxt[:, 0], marker="*", color="tab:red", s=160, label="teach here next")
        else:
            xy, mm = refined.between_xy, refined.between_mm
            title = f"{m.arm} arm, refined\nmedian {np.median(mm):.1f} mm"
            points = ax.scatter(xy[:, 1], xy[:, 0], c=mm, cmap="viridis_r", vmin=0, vmax=20, s=30)
            grid = wb.PLACEMENTS[wb.on_arm_side(wb.PLACEMENTS, as_arm(m.arm))]
            ax.scatter(grid[:, 1], grid[:, 0], marker="s", facecolors="none", edgecolors="tab:red", s=60, label="grid")
        ax.set(xlabel="y (m)", ylabel="x (m)")
        ax.set_title(title, fontsize=9)
        ax.invert_xaxis()  # as the robot sees the bench: its left on the right of the page
        ax.legend(fontsize=7)
        fig.colorbar(points, ax=ax, label="grasp-point error (mm)")
    return fig


def _figure_svm_cv_grid(report: Report):
    s = report.selector
    if s is None:
        return None
    fig, ax = _pyplot().subplots(figsize=(5, 4))
    image = ax.imshow(s.cv_accuracy, cmap="viridis", vmin=0.5, vmax=1.0)
    ax.set_xticks(range(len(s.gamma_values)), [f"{g:g}" for g in s.gamma_values])
    ax.set_yticks(range(len(s.c_values)), [f"{c:g}" for c in s.c_values])
    for (i, j), value in np.ndenumerate(s.cv_accuracy):
        ax.text(j, i, f"{100 * value:.1f}", ha="center", va="center", fontsize=7, color="w" if value < 0.8 else "k")
    ax.set(xlabel="γ", ylabel="C", title="SVM 10-fold accuracy (%)")
    fig.colorbar(image)
    return fig


def _figure_svm_regions(report: Report):
    if report.selector is None or report.selector_points is None:
        return None
    features, labels = report.selector_points
    fixed = np.median(features, axis=0)
    xs, ys, values = decision_grid(
        report.selector, 0, 2, (0.0, 1.0), (features[:, 2].min() - 0.05, features[:, 2].max() + 0.05), fixed
    )
    fig, (ax, bench) = _pyplot().subplots(1, 2, figsize=(10, 4))
    ax.contourf(xs, ys, values > 0, levels=[-0.5, 0.5, 1.5], colors=["#9ecae1", "#fdae6b"], alpha=0.6)
    ax.contour(xs, ys, values, levels=[0.0], colors="k")
    for label, colour, name in ((0, "tab:blue", "left"), (1, "tab:orange", "right")):
        chosen = labels == label
        ax.scatter(features[chosen, 0], features[chosen, 2], s=10, c=colour, label=name)
    ax.set(xlabel=FEATURES[0], ylabel=FEATURES[2], title="[Cx, Hp], the others at median")
    ax.legend(fontsize=7)
    _draw_regions_on_bench(bench, report.selector, features, labels)
    return fig


def _draw_regions_on_bench(ax, selector: HandSelector, features: np.ndarray, labels: np.ndarray) -> None:
    """The selector's arm for a cube anywhere on the bench, seen from the median head angles (where
    the arms separate: left and right of the body), with the training observations' bench points."""
    camera = CameraModel()
    pitch, yaw = np.median(features[:, 2]), np.median(features[:, 3])
    gx, gy = np.meshgrid(np.linspace(*wb.BENCH_X_RANGE, 80), np.linspace(*wb.BENCH_Y_RANGE, 120), indexing="ij")
    marks = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, wb.CUBE_TOP_Z)])
    uv, depth = project(camera, marks, pitch, yaw)
    seen = (depth > 0) & np.all((uv >= 0) & (uv <= 1), axis=1)
    arm = np.full(len(marks), np.nan)
    arm[seen] = selector.predict(np.column_stack([uv[seen], np.full((seen.sum(), 2), [pitch, yaw])]))
    ax.imshow(
        arm.reshape(gx.shape),
        origin="lower",
        aspect="auto",
        cmap="coolwarm",
        alpha=0.5,
        extent=(wb.BENCH_Y_RANGE[0], wb.BENCH_Y_RANGE[1], wb.BENCH_X_RANGE[0], wb.BENCH_X_RANGE[1]),
    )
    points, valid = pixel_to_plane(camera, features[:, :2], features[:, 2], features[:, 3], wb.CUBE_TOP_Z)
    for label, colour, name in ((0, "tab:blue", "left"), (1, "tab:orange", "right")):
        chosen = (labels == label) & valid
        ax.scatter(points[chosen, 1], points[chosen, 0], s=8, c=colour, label=f"{name} (training, own head angles)")
    ax.invert_xaxis()  # as the robot sees the bench
    ax.set(
        xlabel="bench y (m)",
        ylabel="bench x (m)",
        title=f"on the bench, head at pitch {pitch:.2f}, yaw {yaw:.2f} (blank: out of view)",
    )
    ax.legend(fontsize=7)


def _figure_closed_loop(report: Report):
    if not report.trials:
        return None
    fig, ax = _pyplot().subplots(figsize=(7, 3))
    for on_grid, marker, where in ((True, "o", "grid"), (False, "^", "between")):
        for success, colour, outcome in ((True, "tab:green", "reached"), (False, "tab:red", "missed")):
            xy = np.array([t.cube_xy for t in report.trials if t.on_grid == on_grid and t.success == success])
            if len(xy):
                ax.scatter(xy[:, 1], xy[:, 0], marker=marker, c=colour, label=f"{where}, {outcome}")
    ax.scatter(wb.PLACEMENTS[:, 1], wb.PLACEMENTS[:, 0], marker="+", c="k", s=15, lw=0.5, label="taught grid")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.invert_xaxis()
    on, off = (rate_table(report.trials)[where]["overall"] for where in ("on_grid", "off_grid"))
    ax.set(
        xlabel="bench y (m, left is +)",
        ylabel="bench x (m)",
        title=f"closed loop: {on['successes']}/{on['trials']} on grid, {off['successes']}/{off['trials']} off",
    )
    return fig


# Every figure of a report, in the order a reader meets them: file stem → (title, maker).
FIGURES: dict[str, tuple[str, Callable[[Report], Figure | None]]] = {
    "error_histograms": ("End-effector error on held-out grasps", _figure_error_histograms),
    "augmented_vs_original": ("Augmented vs original data", _figure_augmented_vs_original),
    "robustness": ("Robustness to perturbed starts", _figure_robustness),
    "one_to_many_vs_many_to_many": ("One-to-many vs many-to-many (per step)", _figure_one_vs_many),
    "generated_trajectories": ("Generated trajectories from perturbed starts", _figure_generated_trajectories),
    "svm_cv_grid": ("SVM cross-validation grid", _figure_svm_cv_grid),
    "svm_regions": ("SVM decision regions: the thesis's [Cx, Hp] view, and on the bench plane", _figure_svm_regions),
    "closed_loop": ("Closed loop in simulation", _figure_closed_loop),
    "bench_error_map": ("Where on the bench the model is good (★ teach here next)", _figure_bench_error_map),
}
