"""The SDP solvers' names (no imports: the command line's help reads them).

``DEFAULT_SOLVERS`` are tried in order until one's matrices verify in numpy: "IPM"
(``lmi.ipm``, this package's interior-point method, no extra dependency), "CLARABEL" (called
directly, ``lmi.sdp.solve_direct``), "SCS" (through cvxpy). Any other name is handed to cvxpy.
"""

DEFAULT_SOLVERS = ("IPM", "CLARABEL", "SCS")
#: the solvers called without cvxpy (``lmi.sdp.solve_direct``)
DIRECT_SOLVERS = ("IPM", "CLARABEL")


def describe(solvers: tuple[str, ...] = DEFAULT_SOLVERS) -> str:
    """'IPM, then CLARABEL, then SCS' (help texts)."""
    return ", then ".join(solvers)
