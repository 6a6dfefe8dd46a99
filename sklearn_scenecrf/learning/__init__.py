"""Structural-SVM learning: loss-augmented oracles, the 1-slack cutting plane,
block-coordinate Frank-Wolfe, the multi-plane learner, and the exact multiclass
(Crammer-Singer) SVM of the node-only model.
"""
from ..utils._lazy import lazy_getattr
from ._cutting_plane import OneSlackResult, one_slack_cutting_plane, primal_bound, solve_dual_qp
from ._fw import pairwise_fw
from ._learners import LEARNERS, BCFWLearner, LearnerResult, MultiPlaneLearner, OneSlackLearner
from ._oracles import (
    CallbackOracle,
    CertifyingOracle,
    ExpansionOracle,
    MPLPOracle,
    Oracle,
    OracleAnswer,
)

# imported on first use: importing them imports numba
_LAZY = {
    "CrammerSingerResult": "_crammer_singer",
    "crammer_singer": "_crammer_singer",
    "liblinear_problem": "_crammer_singer",
    "objectives": "_crammer_singer",
    "HAVE_NUMBA": "_crammer_singer",
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = [
    "CrammerSingerResult",
    "crammer_singer",
    "liblinear_problem",
    "objectives",
    "HAVE_NUMBA",
    "OneSlackResult",
    "solve_dual_qp",
    "one_slack_cutting_plane",
    "primal_bound",
    "pairwise_fw",
    "LearnerResult",
    "MultiPlaneLearner",
    "OneSlackLearner",
    "BCFWLearner",
    "LEARNERS",
    "OracleAnswer",
    "Oracle",
    "ExpansionOracle",
    "MPLPOracle",
    "CertifyingOracle",
    "CallbackOracle",
]
