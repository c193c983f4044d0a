"""Closed-loop comparisons that stop as soon as the data separate two policies (or a trial budget is
spent), so that a comparison on two cores does not run hours of trials it does not need.

Both policies meet the same trials: trial ``i`` draws its placement (off the grid), head angles and
start from the seed sequence ``(seed, i)``, and each policy is run from that same state. After each
batch the exact McNemar test looks at the discordant trials; to keep the chance of a false
separation over all looks at ``alpha``, each look tests at ``alpha / looks`` (Bonferroni over the
planned looks: conservative, and valid however the looks fall).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from server.evaluation.closed_loop import grasp_once, off_grid_placements
from server.evaluation.statistics import ALPHA, paired_success_p, success_rate
from server.learning.hand_selector import HandSelector
from server.learning.policy import ArmPolicy
from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.robot_model import URDF_MODEL, RobotModel


@dataclass(frozen=True)
class SequentialPlan:
    batch: int = 12  # trials between looks
    budget: int = 120  # trials at most
    alpha: float = ALPHA

    def __post_init__(self) -> None:
        if self.batch < 1 or self.budget < self.batch:
            raise ValueError(
                f"a sequential plan needs 1 ≤ batch ≤ budget, got batch {self.batch}, budget {self.budget}"
            )

    @property
    def looks(self) -> int:
        return math.ceil(self.budget / self.batch)

    @property
    def alpha_per_look(self) -> float:
        return self.alpha / self.looks


def compare_until_separated(
    selector: HandSelector,
    first: dict[str, ArmPolicy],
    second: dict[str, ArmPolicy],
    camera: CameraModel,
    plan: SequentialPlan = SequentialPlan(),
    seed: int = 0,
    truth: RobotModel = URDF_MODEL,
    on_look: Callable[[dict], None] = lambda look: None,
) -> dict:
    """Paired closed-loop trials of two policies (per arm, the hand selector choosing) in batches
    until the McNemar test separates them at ``plan.alpha_per_look`` or ``plan.budget`` trials
    are run; each look's counts and p to ``on_look``; the outcomes, the looks and the verdict.
    The cube is placed only on the sides of the bench whose arm either has a policy for (one
    arm's models are compared on that arm's side)."""
    arms = set(first) | set(second)
    if not arms:
        raise ValueError("neither side of the comparison has a policy")
    outcomes: list[tuple[bool, bool]] = []
    placements: list[list[float]] = []
    looks: list[dict] = []
    from server.sim.scene import Scene  # pybullet: where the loop runs, not where the plan is read

    with Scene(truth) as scene:
        while len(outcomes) < plan.budget:
            for i in range(len(outcomes), min(plan.budget, len(outcomes) + plan.batch)):
                rng = np.random.default_rng([seed, i])
                xy = off_grid_placements(1, rng)[0]
                while wb.arm_for_side(xy[1]) not in arms:
                    xy = off_grid_placements(1, rng)[0]
                state = rng.bit_generator.state
                a = grasp_once(scene, camera, selector, first, xy, False, rng)
                rng.bit_generator.state = state  # the second policy meets the same views and start
                b = grasp_once(scene, camera, selector, second, xy, False, rng)
                outcomes.append((a.success, b.success))
                placements.append(xy.round(5).tolist())
            a_wins, b_wins = (np.array(o) for o in zip(*outcomes, strict=True))
            p = paired_success_p(a_wins, b_wins)
            looks.append(
                {
                    "trials": len(outcomes),
                    "first_successes": int(a_wins.sum()),
                    "second_successes": int(b_wins.sum()),
                    "only_first": int(np.sum(a_wins & ~b_wins)),
                    "only_second": int(np.sum(~a_wins & b_wins)),
                    "p": p,
                }
            )
            on_look(looks[-1])
            if p <= plan.alpha_per_look:
                break
    a_wins, b_wins = (np.array(o) for o in zip(*outcomes, strict=True))
    separated = looks[-1]["p"] <= plan.alpha_per_look
    better = None
    if separated:
        better = "first" if a_wins.sum() > b_wins.sum() else "second"
    return {
        "plan": {
            "batch": plan.batch,
            "budget": plan.budget,
            "alpha": plan.alpha,
            "alpha_per_look": plan.alpha_per_look,
        },
        "looks": looks,
        "separated": separated,
        "better": better,
        "first": success_rate(a_wins).as_dict(),
        "second": success_rate(b_wins).as_dict(),
        "trials": [{"cube_xy": xy, "first": a, "second": b} for xy, (a, b) in zip(placements, outcomes, strict=True)],
    }
