"""Exact dense QP solvers in C99 for the generated MPCs (no allocation, fixed sizes).

Two solvers, written as ``static`` functions into a controller's source:

* ``qp_box``: ``min 0.5 v^T P v + q^T v, lo <= v <= hi`` by primal-dual active-set steps
  (Kunisch & Rendl 2003) warm-started from the last active set, the method of
  :func:`~mpc_muscle.qp.box_active_set.solve_box_qp`; should they cycle, the dual method
  below finishes the solve;
* ``qp_dual``: ``min 0.5 z^T P z + q^T z, A z >= b`` (one-sided rows) by the dual active-set
  method of Goldfarb & Idnani (1983; quadprog's), from the unconstrained minimum, with the
  factorisation ``J^T N = [R; 0]`` of the active rows updated by Givens rotations. It needs no
  feasible start, detects an infeasible problem, and handles the degenerate vertices of the
  soft-bounded MPC QPs (many nearly parallel output rows sharing one slack), where a primal
  active-set method with KKT solves cycled in the tests.

Both need a strictly convex ``P`` (the MPC's ``2 H`` with ``R > 0``, or with the soft bound's
slack weight). The sizes are the controller's: ``QP_N`` variables, ``QP_M`` one-sided rows.
The C is the template ``codegen/templates/qp_dense.c.jinja``.
"""

from __future__ import annotations

from ..templating import render

__all__ = ["QP_TOL", "qp_source"]

#: feasibility / multiplier tolerance of the active-set tests (as the Python box solvers)
QP_TOL = 1e-10


def qp_source(n: int, m: int, box: bool) -> str:
    """Return the C of the QP solvers for ``n`` variables and ``m >= 2 n`` one-sided rows.

    ``box``: with ``qp_box`` (and the Cholesky solve it uses); otherwise ``qp_dual`` only
    (a ``static`` function the controller does not call would be a warning).
    """
    if n < 1 or m < 2 * n:
        raise ValueError(f"qp_source: need n >= 1 and m >= 2 n, got n = {n}, m = {m}")
    return render("qp_dense.c.jinja", {"n": n, "m": m, "box": box, "tol": QP_TOL})
