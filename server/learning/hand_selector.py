"""The hand selector (thesis §3.4, §5.2): an RBF SVM on (Cx, Cy, Hp, Hy) → left (0) / right (1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

FEATURES = ("cx", "cy", "head_pitch", "head_yaw")
ARM_LABEL = {"left": 0, "right": 1}
# The thesis's grid: its best was C = 100, γ = 0.1.
DEFAULT_C = (0.1, 1.0, 10.0, 100.0, 1000.0)
DEFAULT_GAMMA = (0.001, 0.01, 0.1, 1.0, 10.0)


@dataclass
class HandSelector:
    """The fitted RBF SVM as plain arrays (so its file needs no pickle), with the CV table.

    ``decision_function`` is scikit-learn's SVC's for two classes: on standardised features ``z``,
    ``sum_i dual_coef_i · exp(-gamma · |sv_i - z|²) + intercept``, positive for the right arm.
    """

    feature_mean: np.ndarray  # (4,) the standardisation the SVM was fitted behind
    feature_scale: np.ndarray  # (4,)
    support_vectors: np.ndarray  # (S,4) in standardised units
    dual_coef: np.ndarray  # (S,)
    intercept: float
    c_values: tuple[float, ...]
    gamma_values: tuple[float, ...]
    cv_accuracy: np.ndarray  # (len(c_values), len(gamma_values)) mean k-fold accuracy
    best_c: float
    best_gamma: float
    best_accuracy: float

    def summary(self) -> dict:
        """The CV table and the chosen parameters, as plain data (the thesis's Fig. 5.6 comparison)."""
        return {
            "c_values": list(self.c_values),
            "gamma_values": list(self.gamma_values),
            "cv_accuracy": self.cv_accuracy.tolist(),
            "best_c": self.best_c,
            "best_gamma": self.best_gamma,
            "best_accuracy": self.best_accuracy,
        }

    def decision_function(self, features: np.ndarray) -> np.ndarray:
        """``(N,)`` signed distances to the boundary for feature rows ``(N,4)``; > 0: right arm."""
        scaled = (np.atleast_2d(np.asarray(features, float)) - self.feature_mean) / self.feature_scale
        squared = cdist(scaled, self.support_vectors, "sqeuclidean")
        return np.exp(-self.best_gamma * squared) @ self.dual_coef + self.intercept

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Arm labels ``(N,)`` (0 left, 1 right) for feature rows ``(N,4)``."""
        return (self.decision_function(features) > 0).astype(int)


def fit_hand_selector(
    features: np.ndarray,
    labels: np.ndarray,
    c_values: tuple[float, ...] = DEFAULT_C,
    gamma_values: tuple[float, ...] = DEFAULT_GAMMA,
    folds: int = 10,
    seed: int = 0,
) -> HandSelector:
    """Grid over (C, γ) with stratified k-fold cross-validation; refit the best on all rows.

    features: ``(N,4)`` rows (Cx, Cy, Hp, Hy); labels: ``(N,)`` 0/1. Features are standardised
    inside the pipeline, so γ means the same whatever the units of the head angles.
    """
    pipeline = Pipeline([("scale", StandardScaler()), ("svm", SVC(kernel="rbf"))])
    search = GridSearchCV(
        pipeline,
        {"svm__C": list(c_values), "svm__gamma": list(gamma_values)},
        cv=StratifiedKFold(folds, shuffle=True, random_state=seed),
        scoring="accuracy",
        refit=True,
    )
    search.fit(features, labels)
    scaler, svm = search.best_estimator_["scale"], search.best_estimator_["svm"]
    table = np.zeros((len(c_values), len(gamma_values)))
    for params, score in zip(search.cv_results_["params"], search.cv_results_["mean_test_score"], strict=True):
        table[c_values.index(params["svm__C"]), gamma_values.index(params["svm__gamma"])] = score
    return HandSelector(
        feature_mean=scaler.mean_,
        feature_scale=scaler.scale_,
        support_vectors=svm.support_vectors_,
        dual_coef=svm.dual_coef_[0],
        intercept=float(svm.intercept_[0]),
        c_values=tuple(c_values),
        gamma_values=tuple(gamma_values),
        cv_accuracy=table,
        best_c=search.best_params_["svm__C"],
        best_gamma=search.best_params_["svm__gamma"],
        best_accuracy=float(search.best_score_),
    )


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
