"""Layer 2 - the optimal control problem (eq. OCP of the paper).

:mod:`~dfmpc.ocp.structure` writes the robust rows, the policy and the cost as matrices once;
:mod:`~dfmpc.ocp.rowgen` solves the exact OCP fast (row generation on the dualized rows, PIQP);
:mod:`~dfmpc.ocp.dualized` is the straightforward cvxpy formulation (reference, DPP);
:mod:`~dfmpc.ocp.candidate` builds and checks the shifted candidate of Proposition 2.
"""
