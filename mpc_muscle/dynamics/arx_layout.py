"""Where the ARX parameters enter the ARX-form state space: the one home of (A, B) of theta.

``theta = [a_1 .. a_na, b_1 .. b_nb]`` (the thesis regression convention) fills the first row
of ``A`` and, for ``nk = 1``, ``B[0]``; below it ``A`` shifts the past outputs and inputs
(SPEC section 3). :meth:`ThetaLayout.write` writes that structure with item assignments only,
so the same code fills numpy arrays (:meth:`~mpc_muscle.dynamics.arx.ARX.fill_matrices`) and
CasADi matrices (the C export's symbolic rebuild); the compiled copy
(:func:`~mpc_muscle.qp.box_qp_kernel.fill_arx`) takes :attr:`ThetaLayout.a0_index` and
:attr:`ThetaLayout.b0_index` and is held equal to it by tests/test_box_qp_kernel.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["ThetaLayout", "theta_layout"]


@dataclass(frozen=True)
class ThetaLayout:
    """The ARX-form structure of orders ``(na, nb, nk)`` (frozen).

    Attributes
    ----------
    na, n_past_u : int
        Past outputs and past inputs in the state ``x = [y(k) .. y(k-na+1), u(k-1) ..]``.
    a0_index : tuple of int, length ``nx``
        ``A[0, j] = theta[a0_index[j]]``, or 0 where ``a0_index[j] == -1``.
    b0_index : int
        ``B[0] = theta[b0_index]`` (``na``, ``b_1``, when ``nk == 1``), or -1 (``B[0] = 0``).
    """

    na: int
    n_past_u: int
    a0_index: tuple[int, ...]
    b0_index: int

    @property
    def nx(self) -> int:
        """State dimension ``na + n_past_u``."""
        return self.na + self.n_past_u

    def write(self, theta: Any, A: Any, B: Any) -> None:
        """Write ``A`` ``(nx, nx)`` and ``B`` ``(nx, 1)`` of ``theta`` into zeroed matrices.

        Item assignments only: numpy arrays and CasADi ``SX`` / ``MX`` alike.
        """
        na, npu = self.na, self.n_past_u
        for j, idx in enumerate(self.a0_index):
            if idx >= 0:
                A[0, j] = theta[idx]
        for i in range(1, na):
            A[i, i - 1] = 1.0
        for m in range(2, npu + 1):
            A[na + m - 1, na + m - 2] = 1.0
        if self.b0_index >= 0:
            B[0, 0] = theta[self.b0_index]
        if npu > 0:
            B[na, 0] = 1.0


def theta_layout(na: int, nb: int, nk: int) -> ThetaLayout:
    """Return the :class:`ThetaLayout` of an ARX model of orders ``na``, ``nb``, ``nk``."""
    npu = max(nk + nb - 2, 0)
    a0 = list(range(na)) + [-1] * npu
    for m in range(1, npu + 1):     # state na+m-1 holds u(k-m)
        j = m + 2 - nk              # y(k+1) uses b_j u(k+2-nk-j)
        if 1 <= j <= nb:
            a0[na + m - 1] = na + j - 1
    return ThetaLayout(na, npu, tuple(a0), na if nk == 1 else -1)
