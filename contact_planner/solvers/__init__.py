"""Contact-sequence solvers. Every solver takes a gains table (N patterns x M segments).

Modules, one per algorithm: `greedy` (lambda = 0, the Z_N field model),
`potts` (ring Potts chain with switch penalty lambda), `ring_dp` (exact
number of arcs by dynamic programming around the ring: the domain-wall dual
in polynomial time, and the whole front in one pass), `domain_walls` (the paper's
search over all C(M, K) wall placements, the reference), `brute` (all N^M
labellings, tiny instances only), `constrained` (drift-bounded planning),
`chain_dp` (exact K switches with forbidden transitions: the pattern in the state),
`se2_dp` (exact K switches on the composed SE(2) displacement of the true model).
"""

from contact_planner.solvers.base import Constraints, Solution

__all__ = ["Constraints", "Solution"]
