"""Plain-loop reference of one finite-horizon MaxEnt pass (backward + forward), for tests and the
speed benchmark: Python loops over time, states, actions and the nonzero successors, no numpy in
the inner loops. Same maths as :mod:`distirl.irl.maxent` (Ziebart et al. 2008, Algorithm 1, in
log space)."""
from __future__ import annotations

import math
from collections.abc import Sequence


def maxent_pass_loops(succ: Sequence[Sequence[Sequence[tuple[int, float]]]], r: Sequence[float],
                      p0: Sequence[float], T: int) -> tuple[list[float], list[float]]:
    """Return (expected SVF D summed over T steps, V_0) for state reward ``r``."""
    S = len(succ)
    A = len(succ[0])
    V = [0.0] * S
    policy: list[list[list[float]]] = [[] for _ in range(T)]
    for t in range(T - 1, -1, -1):
        V_new = [0.0] * S
        pi_t = []
        for s in range(S):
            q = []
            for a in range(A):
                acc = 0.0
                for k, p in succ[s][a]:
                    acc += p * V[k]
                q.append(r[s] + acc)
            m = max(q)
            z = 0.0
            for a in range(A):
                z += math.exp(q[a] - m)
            v = m + math.log(z)
            V_new[s] = v
            pi_t.append([math.exp(q[a] - v) for a in range(A)])
        V = V_new
        policy[t] = pi_t
    D = list(p0)
    total = list(p0)
    for t in range(T - 1):
        D_next = [0.0] * S
        for s in range(S):
            if D[s] == 0.0:
                continue
            for a in range(A):
                w = D[s] * policy[t][s][a]
                for k, p in succ[s][a]:
                    D_next[k] += w * p
        D = D_next
        for s in range(S):
            total[s] += D[s]
    return total, V
