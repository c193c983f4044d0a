"""The transform model (thesis §3.2): re-target a template to new endpoints, and augmentation.

The thesis gives two situations — keep the start and scale to a new end,
``j'ᵢ = α(jᵢ − j₁) + j₁`` with ``α = (jᵀ − j₁)/(j_t − j₁)``, and keep the end and move the start,
``j'ᵢ = α(jᵢ − j_t) + j_t`` with ``α = (j⁰ − j_t)/(j₁ − j_t)`` — and applies one after the other
when both change. Each is an affine map of the joint value, so their composition is the one
affine map that sends j₁ → j⁰ and j_t → jᵀ: ``j'ᵢ = j⁰ + (jᵢ − j₁)(jᵀ − j⁰)/(j_t − j₁)``. That
form covers all three situations and is undefined where the template joint barely moves
(|j_t − j₁| tiny); there the template is shifted by a linear ramp of the endpoint offsets instead,
which also passes exactly through both new endpoints and keeps the template's shape.

The scale is also ill-conditioned where a joint swings far beyond its endpoints on the way, for
example a shoulder lifted sideways to clear the bench and lowered again (net motion small, swing
large): multiplying that swing by (jᵀ − j⁰)/(j_t − j₁) can throw it past the joint limits, or flip
it, so the arm sweeps through the bench. We therefore treat a joint as degenerate when its
peak-to-peak range in the template exceeds ``MAX_SWING_RATIO`` × its net motion; a monotonic joint
(ratio 1) is always scaled, as in the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEGENERATE_MOTION = 1e-3  # rad: below this net motion a joint's scale is meaningless
MAX_SWING_RATIO = 2.0  # peak-to-peak / net motion above which a joint is shifted, not scaled
START_SPREAD = 0.2  # rad: thesis, random starts within ±0.2 rad of the template's start


def scaled_joints(template: np.ndarray) -> np.ndarray:
    """``(J,)`` True where the affine scale is used for ``template`` ``(S,J)``, False for the ramp."""
    motion = np.abs(template[-1] - template[0])
    swing = template.max(axis=0) - template.min(axis=0)
    return (motion >= DEGENERATE_MOTION) & (swing <= MAX_SWING_RATIO * motion)


def transform_to_endpoints(template: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Re-target ``template`` ``(S,J)`` to begin at ``start`` and finish at ``end``.

    start, end: ``(N,J)`` (or ``(J,)``). Returns ``(N,S,J)`` (or ``(S,J)``) trajectories whose
    first step is exactly ``start`` and last step exactly ``end``.
    """
    template = np.asarray(template)
    single = np.ndim(start) == 1
    start, end = np.atleast_2d(start), np.atleast_2d(end)
    first, last = template[0], template[-1]
    motion = last - first  # (J,)
    degenerate = ~scaled_joints(template)
    scale = (end - start) / np.where(degenerate, 1.0, motion)  # (N,J)
    out = (template - first)[None] * scale[:, None, :]
    out += start[:, None, :]
    if degenerate.any():
        ramp = np.linspace(0.0, 1.0, len(template))[None, :, None]
        d = degenerate
        out[:, :, d] = (
            template[None, :, d]
            + (start[:, d] - first[d])[:, None] * (1 - ramp)
            + (end[:, d] - last[d])[:, None] * ramp
        )
    # Pin the endpoints: floating-point rounding must not move them off the requested values.
    out[:, 0], out[:, -1] = start, end
    return out[0] if single else out


@dataclass(frozen=True)
class AugmentedSet:
    inputs: np.ndarray  # (N,9) float32: Cx, Cy, Hp, Hy, J0 (5)
    trajectories: np.ndarray  # (N,S,5) float32
    target_index: np.ndarray  # (N,) int: which J_T each row grasps (for splits by target)


def augment(
    template: np.ndarray,
    targets: np.ndarray,
    observations: np.ndarray,
    observation_target: np.ndarray,
    starts_per_observation: int,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    start_spread: float = START_SPREAD,
) -> AugmentedSet:
    """Training rows for every (J_T, observation) × random start.

    template: ``(S,5)``, or ``(K,S,5)``: one per target (each grasp shaped by its own demos);
    targets: ``(K,5)`` J_T; observations: ``(M,4)`` rows (Cx, Cy, Hp, Hy);
    observation_target: ``(M,)`` index into ``targets``; lower/upper: ``(5,)`` joint limits.
    Starts are uniform within ±start_spread of the template's start, clipped to the limits, and
    so are the trajectories (their endpoints are inside the limits already, so they stay exact).
    Returns ``M × starts_per_observation`` rows.
    """
    m = len(observations)
    n = m * starts_per_observation
    row_observation = np.repeat(np.arange(m), starts_per_observation)
    row_target = np.asarray(observation_target)[row_observation]
    templates = np.broadcast_to(template, (len(targets), *template.shape[-2:])).astype(np.float32)
    starts = templates[row_target, 0] + rng.uniform(-start_spread, start_spread, (n, 5))
    np.clip(starts, lower, upper, out=starts)
    # float32 throughout: half the memory traffic, and what the networks train on anyway.
    trajectories = np.empty((n, templates.shape[1], 5), np.float32)
    for k in np.unique(row_target):
        rows = row_target == k
        trajectories[rows] = transform_to_endpoints(
            templates[k], starts[rows].astype(np.float32), np.tile(targets[k].astype(np.float32), (int(rows.sum()), 1))
        )
    np.clip(trajectories, lower.astype(np.float32), upper.astype(np.float32), out=trajectories)
    inputs = np.concatenate([observations[row_observation], starts], axis=1).astype(np.float32)
    return AugmentedSet(inputs, trajectories, row_target)
