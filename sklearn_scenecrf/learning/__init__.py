"""Structural-SVM learning: loss-augmented oracles, the 1-slack cutting plane,
block-coordinate Frank-Wolfe, the multi-plane learner, and the exact multiclass
(Crammer-Singer) SVM of the node-only model.
"""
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


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
