"""The factor graph's solver pieces: Levenberg-Marquardt driven from Python with the
keyframe elimination ordering (:mod:`~inswind.estimators.fgo.solver.levenberg_marquardt`)
and the marginal covariances (:mod:`~inswind.estimators.fgo.solver.marginals`)."""

from inswind.estimators.fgo.solver.levenberg_marquardt import (
    LevenbergMarquardt,
    keyframe_dissection_ordering,
    solve_levenberg_marquardt,
)
from inswind.estimators.fgo.solver.marginals import ConsistentMarginals, QrMarginals

__all__ = ["LevenbergMarquardt", "keyframe_dissection_ordering", "solve_levenberg_marquardt",
           "ConsistentMarginals", "QrMarginals"]
