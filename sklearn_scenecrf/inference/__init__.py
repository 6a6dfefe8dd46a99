"""Maximising an energy: the exact MIP and the LP relaxation (HiGHS), roof duality
(QPBO) and its completions, move making, message passing (MPLP), the compiled
graph-cut kernels, and the registry with its fallback chain.
"""
from ..utils._lazy import lazy_getattr
from ._graphcut import (
    CompiledKernelWarning,
    TriangleMessages,
    compiled_expansion,
    compiled_icm,
    expansion_inference,
    mplp_decode,
    mplp_triangles,
)
from ._message_passing import MPLPResult, edge_matchings, mplp, mplp_triplets, prune_labels
from ._mip import (
    InferenceTimeLimitWarning,
    WarmStartLP,
    build_program,
    solve_lp,
    solve_mip,
    solve_pulp,
)
from ._qpbo import (
    condition,
    expansion,
    fix_dominated,
    icm,
    solve_expansion,
    solve_qpbo,
    solve_qpbo_complete,
    solve_roof_dual,
    sum_to_one_reparametrization,
    use_compiled,
)
from ._registry import (
    INFERENCE_METHODS,
    SINGLE_LABEL_ONLY,
    InferenceFallbackWarning,
    backend_function,
    fallback_chain,
    get_inference,
    run_chain,
)

# imported on first use: importing them imports numba
_LAZY = {
    "NUMBA_AVAILABLE": "_graphcut",
}

__getattr__ = lazy_getattr(__name__, _LAZY)


__all__ = [
    "NUMBA_AVAILABLE",
    "CompiledKernelWarning",
    "expansion_inference",
    "mplp_decode",
    "mplp_triangles",
    "TriangleMessages",
    "compiled_icm",
    "compiled_expansion",
    "MPLPResult",
    "edge_matchings",
    "mplp",
    "mplp_triplets",
    "prune_labels",
    "solve_mip",
    "solve_lp",
    "solve_pulp",
    "build_program",
    "WarmStartLP",
    "InferenceTimeLimitWarning",
    "solve_qpbo",
    "solve_expansion",
    "use_compiled",
    "solve_qpbo_complete",
    "condition",
    "icm",
    "expansion",
    "sum_to_one_reparametrization",
    "fix_dominated",
    "solve_roof_dual",
    "get_inference",
    "fallback_chain",
    "INFERENCE_METHODS",
    "InferenceFallbackWarning",
    "run_chain",
    "backend_function",
    "SINGLE_LABEL_ONLY",
]
