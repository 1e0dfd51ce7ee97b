"""The paper's losses (Eq. 1-2), per hypothesis.

Shapes: H hypotheses, N trajectories, T steps, K modes.  ``beliefs: (H, N, T, K)``,
``mask: (N, T) bool`` marks valid steps, ``success: (N,) bool``, ``F: (K, K)``.
Every loss returns ``(H,)`` so independent hypotheses train side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class LossWeights:
    """lambda_s, lambda_f, lambda_i of Eq. 2 (the authors' code: 1000 / 1 / 10), and the
    weight of the initial-mode prior."""

    success: float = 1000.0
    failure: float = 1.0
    init_final: float = 10.0
    initial_mode_prior: float = 0.0  # not in the paper: see initial_mode_prior()


def transition_scores(beliefs: torch.Tensor, feasibility: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``f_{t,t+1} = b_t^T F b_{t+1}``: ``(H, N, T-1)``, zero on pairs that touch padding."""
    scores = torch.einsum("hntk,kl,hntl->hnt", beliefs[:, :, :-1], feasibility, beliefs[:, :, 1:])
    return scores * (mask[:, 1:]).to(scores.dtype)


def success_loss(scores: torch.Tensor, mask: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
    """``L_succ = -1/M sum_{tau+} 1/(T-1) sum_t f_t``."""
    pairs = (mask[:, 1:].sum(1)).clamp_min(1).to(scores.dtype)
    per_traj = scores.sum(-1) / pairs
    weight = success.to(scores.dtype)
    return -(per_traj * weight).sum(-1) / weight.sum().clamp_min(1)


def failure_loss(scores: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
    """``L_fail = 1/N sum_{tau-} max(-1, sum_t f_t)``."""
    per_traj = scores.sum(-1).clamp_min(-1.0)
    weight = (~success).to(scores.dtype)
    return (per_traj * weight).sum(-1) / weight.sum().clamp_min(1)


def init_final_loss(log_beliefs: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """``L_init + L_final``: cross-entropy of the first state against mode 0 and of the
    last valid state against mode K-1.  ``log_beliefs: (H, N, T, K)``, ``lengths: (N,)``."""
    n = log_beliefs.shape[1]
    first = log_beliefs[:, :, 0, 0]
    last = log_beliefs[:, torch.arange(n), lengths - 1, -1]
    return -(first.mean(-1) + last.mean(-1))


def initial_mode_prior(logits: torch.Tensor) -> torch.Tensor:
    """Mean belief in any mode but the first, ``logits: (H, P, K)`` -> ``(H,)``.

    Not in the paper: a tie-breaker among groundings that explain the labels equally well.
    Evaluated on points spread over the state space, it leaves states that no label
    constrains in the initial mode instead of letting a later mode spill over them."""
    return (1.0 - torch.softmax(logits, dim=-1)[..., 0]).mean(-1)


def total_loss(logits: torch.Tensor, feasibility: torch.Tensor, mask: torch.Tensor, success: torch.Tensor,
               lengths: torch.Tensor, weights: LossWeights) -> dict[str, torch.Tensor]:
    """All terms and their weighted sum, each ``(H,)``.  ``logits: (H, N, T, K)``."""
    log_beliefs = torch.log_softmax(logits, dim=-1)
    scores = transition_scores(log_beliefs.exp(), feasibility, mask)
    terms = {
        "succ": success_loss(scores, mask, success),
        "fail": failure_loss(scores, success),
        "init_final": init_final_loss(log_beliefs, lengths),
    }
    terms["total"] = (weights.success * terms["succ"] + weights.failure * terms["fail"]
                      + weights.init_final * terms["init_final"])
    return terms
