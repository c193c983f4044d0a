"""The hand selector (thesis §3.4, §5.2): an RBF SVM choosing the left (0) or right (1) arm.

It takes the camera's observation rows (Cx, Cy, Hp, Hy) and learns either on them as they are
(``pixel``, the thesis's features) or on the bench point the pixel's ray meets through the
planner's model of the camera (``bench``, the default): the head's geometry undone, so a view
from a head angle it was not trained on lands where the taught ones did, and the boundary between
the arms is a line on the bench rather than a surface in four dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from server.learning.dataset import INPUT_NAMES, InputMode, observation_features
from server.robot.camera import CameraModel
from server.robot.robot_model import URDF_MODEL, RobotModel

if TYPE_CHECKING:  # scikit-learn is imported where a selector is fitted: serving one needs numpy alone
    from sklearn.pipeline import Pipeline

FEATURES = INPUT_NAMES["pixel"]
ARM_LABEL = {"left": 0, "right": 1}
# The thesis's grid: its best was C = 100, γ = 0.1.
DEFAULT_C = (0.1, 1.0, 10.0, 100.0, 1000.0)
DEFAULT_GAMMA = (0.001, 0.01, 0.1, 1.0, 10.0)
# A bench point farther than this from every taught target of the chosen arm is one its targets do
# not cover: the taught grid's spacing is 4-6 cm, so this is beyond the middle of any gap in it.
COVERED_M = 0.06
MIRROR_WEIGHT = 0.3  # a bench point mirrored to the other arm, against 1 for a taught one (_fit)


@dataclass
class HandSelector:
    """The fitted RBF SVM as plain arrays (so its file needs no pickle), with the CV table.

    ``decision_function`` is scikit-learn's SVC's for two classes: on standardised features ``z``,
    ``sum_i dual_coef_i · exp(-gamma · |sv_i - z|²) + intercept``, positive for the right arm. F is
    4 for ``pixel`` inputs, 2 for ``bench``.
    """

    feature_mean: np.ndarray  # (F,) the standardisation the SVM was fitted behind
    feature_scale: np.ndarray  # (F,)
    support_vectors: np.ndarray  # (S,F) in standardised units
    dual_coef: np.ndarray  # (S,)
    intercept: float
    c_values: tuple[float, ...]
    gamma_values: tuple[float, ...]
    cv_accuracy: np.ndarray  # (len(c_values), len(gamma_values)) mean k-fold accuracy
    best_c: float
    best_gamma: float
    best_accuracy: float
    inputs: InputMode = "pixel"
    robot: dict[str, float] = field(default_factory=dict)  # bench inputs: the camera it sees through
    # (K,3) the taught marks' bench points (x, y) and their arm's label: what the selector's targets cover
    taught: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Accuracy on observations it was not fitted on: views from head angles outside its training's,
    # and placements it was not taught (None: not measured)
    new_views_accuracy: float | None = None
    new_placements_accuracy: float | None = None

    @cached_property
    def robot_model(self) -> RobotModel:
        return RobotModel.from_dict(self.robot)

    def features(self, observations: np.ndarray) -> np.ndarray:
        """``(N,F)`` what the SVM learns on, for observation rows ``(N,4)`` (Cx, Cy, Hp, Hy)."""
        return selector_features(observations, self.inputs, self.robot_model)

    def summary(self) -> dict:
        """The CV table and the chosen parameters, as plain data (the thesis's Fig. 5.6 comparison)."""
        return {
            "inputs": self.inputs,
            "new_views_accuracy": self.new_views_accuracy,
            "new_placements_accuracy": self.new_placements_accuracy,
            "c_values": list(self.c_values),
            "gamma_values": list(self.gamma_values),
            "cv_accuracy": self.cv_accuracy.tolist(),
            "best_c": self.best_c,
            "best_gamma": self.best_gamma,
            "best_accuracy": self.best_accuracy,
        }

    def decision_function(self, observations: np.ndarray) -> np.ndarray:
        """``(N,)`` signed distances to the boundary for observation rows ``(N,4)``; > 0: right arm."""
        return self._decide(self.features(observations))

    def _decide(self, features: np.ndarray) -> np.ndarray:
        scaled = (features - self.feature_mean) / self.feature_scale  # (N,F)
        # |z - sv|² expanded, as scikit-learn's RBF kernel computes it: numpy alone (scipy.spatial
        # would add 19 MB to every API process), and no (N,S,F) array for a view's grid of points.
        squared = (
            np.sum(scaled**2, axis=1)[:, None]
            + np.sum(self.support_vectors**2, axis=1)[None, :]
            - 2.0 * scaled @ self.support_vectors.T
        )  # (N,S)
        return np.exp(-self.best_gamma * np.maximum(squared, 0.0)) @ self.dual_coef + self.intercept

    def predict(self, observations: np.ndarray) -> np.ndarray:
        """Arm labels ``(N,)`` (0 left, 1 right) for observation rows ``(N,4)``."""
        return (self.decision_function(observations) > 0).astype(int)

    def uncovered(self, observation: np.ndarray, arm_label: int, reach_m: float = COVERED_M) -> str | None:
        """Why the chosen arm's targets do not cover this observation's bench point (None: they
        do, or the selector learnt without a camera model to place it)."""
        mine = self.taught[self.taught[:, 2] == arm_label, :2]
        if self.inputs != "bench" or len(mine) == 0:
            return None
        point = self.features(observation)[0]
        nearest = float(np.min(np.linalg.norm(mine - point, axis=1)))
        if nearest <= reach_m:
            return None
        arm = next(name for name, label in ARM_LABEL.items() if label == arm_label)
        return (
            f"the mark at ({point[0]:.3f}, {point[1]:.3f}) m is {1000 * nearest:.0f} mm from the {arm} arm's "
            f"nearest taught target: its targets do not cover it (teach one near it)"
        )


def fit_hand_selector(
    observations: np.ndarray,
    labels: np.ndarray,
    inputs: InputMode = "bench",
    robot: RobotModel = URDF_MODEL,
    c_values: tuple[float, ...] = DEFAULT_C,
    gamma_values: tuple[float, ...] = DEFAULT_GAMMA,
    folds: int = 10,
    seed: int = 0,
    placements: np.ndarray | None = None,
) -> HandSelector:
    """Grid over (C, γ) with stratified k-fold cross-validation; refit the best on all rows.

    observations: ``(N,4)`` rows (Cx, Cy, Hp, Hy); labels: ``(N,)`` 0/1; ``inputs`` what the SVM
    learns on (through ``robot``'s camera for ``bench``); ``placements`` ``(N,)`` which taught
    target each row sees (to measure the accuracy at untaught placements; None: not measured).
    Features are standardised inside the pipeline, so γ means the same whatever their units.
    """
    from sklearn.model_selection import GridSearchCV, StratifiedGroupKFold, StratifiedKFold

    observations = np.asarray(observations, float)
    features = selector_features(observations, inputs, robot)
    # Views of one target are near copies of each other: on bench inputs (where the placement is
    # what the SVM sees) the folds hold out whole targets, so the score is one at untaught places.
    # Each fold must leave every arm some targets to learn from: with fewer targets per arm than
    # folds, fewer folds; with one an arm, views are split instead (the most there is to measure).
    grouped = inputs == "bench" and placements is not None
    if grouped:
        per_arm = min(len(set(placements[labels == label].tolist())) for label in set(labels.tolist()))  # type: ignore[index]
        grouped, folds = per_arm >= 2, min(folds, per_arm) if per_arm >= 2 else folds
    splitter = StratifiedGroupKFold if grouped else StratifiedKFold
    search = GridSearchCV(
        _svm(),
        {"svm__C": list(c_values), "svm__gamma": list(gamma_values)},
        cv=splitter(folds, shuffle=True, random_state=seed),
        scoring="accuracy",
        refit=_best_of_ties,
    )
    search.fit(features, labels, groups=placements if grouped else None)
    mirror = inputs == "bench"
    best = search.best_params_
    fitted = _fit(features, labels, best, mirror)
    scaler, svm = fitted["scale"], fitted["svm"]
    table = np.zeros((len(c_values), len(gamma_values)))
    for params, score in zip(search.cv_results_["params"], search.cv_results_["mean_test_score"], strict=True):
        table[c_values.index(params["svm__C"]), gamma_values.index(params["svm__gamma"])] = score
    best_score = float(search.cv_results_["mean_test_score"][search.best_index_])
    held_views = _held_out_accuracy(features, labels, _view_groups(observations), best, mirror)
    held_places = None if placements is None else _held_out_accuracy(features, labels, placements, best, mirror)
    return HandSelector(
        feature_mean=scaler.mean_,
        feature_scale=scaler.scale_,
        support_vectors=svm.support_vectors_,
        dual_coef=svm.dual_coef_[0],
        intercept=float(svm.intercept_[0]),
        c_values=tuple(c_values),
        gamma_values=tuple(gamma_values),
        cv_accuracy=table,
        best_c=best["svm__C"],
        best_gamma=best["svm__gamma"],
        best_accuracy=best_score,
        inputs=inputs,
        robot={k: v for k, v in robot.as_dict().items() if v},
        taught=_taught_points(features, inputs, labels, placements),
        new_views_accuracy=held_views,
        new_placements_accuracy=held_places,
    )


def _best_of_ties(results: dict) -> int:
    """The grid point with the best mean accuracy; among equals (a separable bench scores 100 % at
    most of the grid) the stiffest margin (largest C) with the kernel width nearest the data's
    spread (γ nearest 1 on standardised features): the weakest fits tie too, but a decision that
    hangs on the intercept alone flips as soon as a placement is left out."""
    scores = np.asarray(results["mean_test_score"])
    tied = np.flatnonzero(scores >= scores.max() - 1e-12)
    rank = [(-results["param_svm__C"][i], abs(np.log10(results["param_svm__gamma"][i]))) for i in tied]
    return int(tied[min(range(len(tied)), key=rank.__getitem__)])


def _svm() -> Pipeline:
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    return Pipeline([("scale", StandardScaler()), ("svm", SVC(kernel="rbf"))])


def _view_groups(observations: np.ndarray, bins: int = 4) -> np.ndarray:
    """``(N,)`` each row's head-angle group: the quartile of its head yaw, so holding a group out
    leaves views from head angles the fit never saw."""
    yaw = observations[:, 3]
    edges = np.quantile(yaw, np.linspace(0, 1, bins + 1)[1:-1])
    return np.searchsorted(edges, yaw, side="right")


def _fit(features: np.ndarray, labels: np.ndarray, best: dict, mirror: bool) -> Pipeline:
    """The SVM at the chosen C, γ on ``features`` ``(N,F)``; ``mirror`` (bench points): with each
    row mirrored about the body's midline as the other arm's, at MIRROR_WEIGHT.

    Pepper's arms mirror each other: what the left arm grasps at (x, y) the right grasps at (x, −y).
    Where the taught grids leave the midline open (half the placements taught, the innermost on
    one side only), the boundary of an SVM on the taught rows alone falls wherever the two arms'
    nearest targets happen to be, and a cube on one side goes to the other arm; the mirrored rows
    put it on the midline there, and weigh less than a taught row where the lab taught otherwise."""
    weights = np.ones(len(labels))
    if mirror:
        features = np.vstack([features, features * np.array([1.0, -1.0])])
        labels = np.concatenate([labels, 1 - labels])
        weights = np.concatenate([weights, np.full(len(weights), MIRROR_WEIGHT)])
    return _svm().set_params(**best).fit(features, labels, svm__sample_weight=weights)


def _held_out_accuracy(
    features: np.ndarray, labels: np.ndarray, groups: np.ndarray, best: dict, mirror: bool
) -> float | None:
    """The share of rows classified right by a fit (at the chosen C, γ, as ``_fit`` fits) that saw
    none of their group; None when a group's absence leaves one arm only."""
    right = 0
    for group in np.unique(groups):
        held = groups == group
        if len(set(labels[~held].tolist())) < 2:
            return None
        fit = _fit(features[~held], labels[~held], best, mirror)
        right += int((fit.predict(features[held]) == labels[held]).sum())
    return right / len(labels)


def selector_features(observations: np.ndarray, inputs: InputMode, robot: RobotModel) -> np.ndarray:
    """``(N,F)`` the SVM's features for observation rows ``(N,4)``: the rows (``pixel``) or their
    bench points through ``robot``'s camera (``bench``)."""
    return observation_features(np.atleast_2d(observations), inputs, CameraModel(), robot)


def _taught_points(
    points: np.ndarray, inputs: InputMode, labels: np.ndarray, placements: np.ndarray | None
) -> np.ndarray:
    """``(K,3)`` each taught target's bench point (the mean of its views' ``points``) and arm
    label; empty for pixel inputs or without ``placements``."""
    if inputs != "bench" or placements is None:
        return np.zeros((0, 3))
    keys = sorted({(int(label), int(place)) for label, place in zip(labels, placements, strict=True)})
    rows = []
    for label, place in keys:
        mine = (labels == label) & (placements == place)
        rows.append([*points[mine].mean(axis=0), label])
    return np.array(rows, float)


def decision_grid(
    selector: HandSelector,
    x_feature: int,
    y_feature: int,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    fixed: np.ndarray,
    resolution: int = 100,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The SVM's decision function over two features with the others held at ``fixed`` ``(4,)``.

    Returns grid coordinates ``(R,)``, ``(R,)`` and values ``(R,R)`` (rows follow y); positive
    values choose the right arm. For the thesis's Fig. 5.6, x_feature = 0 (Cx), y_feature = 2 (Hp).
    """
    xs = np.linspace(*x_range, resolution)
    ys = np.linspace(*y_range, resolution)
    gx, gy = np.meshgrid(xs, ys)
    rows = np.tile(np.asarray(fixed, float), (gx.size, 1))
    rows[:, x_feature] = gx.ravel()
    rows[:, y_feature] = gy.ravel()
    return xs, ys, selector.decision_function(rows).reshape(gx.shape)
