"""How the simulated arm moves when the teacher asks it somewhere: as an arm does, not as the GUI's
updates do.

A drag or a slider only sets a goal. Each tick of a fixed clock moves the joints one period along a
time-optimal, jerk-limited path to it (Ruckig's online trajectory generation): the speed, the
acceleration and the jerk stay within their limits, the approach to a still goal ends on it without
overshoot, and a goal that moves while the arm is under way is chased from the arm's real state
(position, speed and acceleration), so the motion stays smooth however often, or seldom, the goal
moves. What a recording samples is this motion, one sample per tick.
"""

from __future__ import annotations

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig


class JointFollower:
    """Joints ``(D,)`` following a goal within velocity, acceleration and jerk limits ``(D,)``,
    advanced by ``tick`` one ``period_s`` at a time, never by the wall clock: the motion is the
    same on a busy machine as on an idle one."""

    def __init__(
        self,
        position: np.ndarray,
        max_velocity: np.ndarray,
        max_acceleration: np.ndarray,
        max_jerk: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        period_s: float,
    ) -> None:
        dofs = len(position)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self._generator = Ruckig(dofs, period_s)
        self._input = InputParameter(dofs)
        self._output = OutputParameter(dofs)
        self._input.max_velocity = list(map(float, max_velocity))
        self._input.max_acceleration = list(map(float, max_acceleration))
        self._input.max_jerk = list(map(float, max_jerk))
        self._input.min_position, self._input.max_position = self.lower.tolist(), self.upper.tolist()
        self._input.target_velocity = [0.0] * dofs
        self._input.target_acceleration = [0.0] * dofs
        self.goal: np.ndarray | None = None
        self.place(position)

    def place(self, position: np.ndarray) -> None:
        """Put the joints at ``position`` at once, at rest (a teleport: no goal left)."""
        self.position = np.clip(np.asarray(position, float), self.lower, self.upper)
        self.velocity = np.zeros_like(self.position)
        self._input.current_position = self.position.tolist()
        self._input.current_velocity = [0.0] * len(self.position)
        self._input.current_acceleration = [0.0] * len(self.position)
        self.goal = None

    def move_to(self, goal: np.ndarray) -> None:
        """Go to ``goal`` ``(D,)`` (clipped to the limits) from wherever the joints are now."""
        self.goal = np.clip(np.asarray(goal, float), self.lower, self.upper)
        self._input.target_position = self.goal.tolist()

    @property
    def moving(self) -> bool:
        return self.goal is not None

    def tick(self) -> np.ndarray:
        """One period of motion; the joints' new position ``(D,)``."""
        if self.goal is None:
            return self.position
        result = self._generator.update(self._input, self._output)
        if result not in (Result.Working, Result.Finished):
            # No path within the limits from this state (braking from full speed towards a joint
            # limit the goal was moved to): the arm stops where it is rather than pass the limit.
            self.place(self.position)
            return self.position
        self._output.pass_to_input(self._input)
        if result == Result.Finished:  # on the goal: exactly there, at rest, so a hold is a hold
            self.place(self.goal)
        else:
            self.position = np.array(self._output.new_position)
            self.velocity = np.array(self._output.new_velocity)
        return self.position
