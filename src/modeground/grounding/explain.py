"""Explanations: the most likely mode sequence that agrees with a trajectory's label.

For a successful trajectory, the best path under the current beliefs that starts in mode
0, ends in mode K-1 and takes only feasible transitions; for a failing one, the best such
start-to-end path that takes at least one infeasible transition.  Both by Viterbi over
``(mode, has-failed)`` states, vectorised over trajectories.

Used as cross-entropy targets these give the paper's objective a non-saturating gradient:
through a saturated softmax, ``b_t^T F b_{t+1}`` cannot revive a mode whose belief has
collapsed to zero everywhere (successes then jump over it), while the log-likelihood of an
explanation that needs that mode pulls its belief up wherever the explanation puts it.
"""

from __future__ import annotations

import torch

NEG = -1e9


def _transition_costs(feasible: torch.Tensor) -> torch.Tensor:
    """``(2K, 2K)`` log-costs between states ``s = mode * 2 + flag``: feasible steps keep
    the flag, an infeasible step sets it, and after a failure anything goes."""
    k = len(feasible)
    allowed = torch.zeros((k, 2, k, 2), dtype=torch.bool, device=feasible.device)
    allowed[:, 0, :, 0] = feasible
    allowed[:, 0, :, 1] = ~feasible
    allowed[:, 1, :, 1] = True
    return torch.where(allowed.reshape(2 * k, 2 * k), 0.0, NEG)


@torch.no_grad()
def explain(log_beliefs: torch.Tensor, feasible: torch.Tensor, success: torch.Tensor,
            lengths: torch.Tensor) -> torch.Tensor:
    """Best label-consistent mode paths.

    ``log_beliefs: (N, T, K)``, ``feasible: (K, K) bool`` (the diagonal feasible),
    ``success: (N,) bool``, ``lengths: (N,)`` -> ``(N, T) int64`` modes (padding: -1).
    """
    n, t, k = log_beliefs.shape
    device = log_beliefs.device
    emit = log_beliefs.float().repeat_interleave(2, dim=-1)  # (N, T, 2K): flag does not change the belief
    costs = _transition_costs(feasible)
    score = torch.full((n, 2 * k), NEG, device=device)
    score[:, 0] = emit[:, 0, 0]  # start in mode 0, not yet failed
    back = torch.empty((t, n, 2 * k), dtype=torch.long, device=device)
    stay = torch.arange(2 * k, device=device).expand(n, -1)
    for step in range(1, t):
        best, arg = (score[:, :, None] + costs).max(1)
        active = (step < lengths)[:, None]
        score = torch.where(active, best + emit[:, step], score)
        back[step] = torch.where(active, arg, stay)
    state = torch.full((n,), (k - 1) * 2, dtype=torch.long, device=device) + (~success).long()
    rows = torch.arange(n, device=device)
    paths = torch.empty((n, t), dtype=torch.long, device=device)
    for step in range(t - 1, -1, -1):
        paths[:, step] = state // 2
        if step > 0:
            state = back[step, rows, state]
    return torch.where(torch.arange(t, device=device)[None, :] < lengths[:, None], paths, -1)
