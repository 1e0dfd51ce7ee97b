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
    """lambda_s, lambda_f, lambda_i of Eq. 2 (the authors' code: 1000 / 1 / 10), lambda_d of
    Eq. 3 (the dynamics loss, for underactuated systems) and the weights of the
    initial-mode prior and the outcome loss."""

    success: float = 1000.0
    failure: float = 1.0
    init_final: float = 10.0
    dynamics: float = 0.0
    initial_mode_prior: float = 0.0  # not in the paper: see initial_mode_prior()
    outcome: float = 0.0  # not in the paper: see outcome_loss()


def transition_scores(beliefs: torch.Tensor, feasibility: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``f_{t,t+1} = b_t^T F b_{t+1}``: ``(H, N, T-1)``, zero on pairs that touch padding."""
    heads, n, steps, modes = beliefs.shape
    # b_t F as one (H*N*(T-1), K) by (K, K) product, then the modes summed one by one:
    # einsum's rounding (it runs the contraction as N*T batched 1 x K by K x 1 products) at
    # two thirds of its time
    flat = beliefs[:, :, :-1].reshape(-1, modes) @ feasibility
    products = flat.reshape(heads, n, steps - 1, modes) * beliefs[:, :, 1:]
    scores = sum((products[..., k] for k in range(1, modes)), products[..., 0])
    return scores * (mask[:, 1:]).to(scores.dtype)


def success_loss(scores: torch.Tensor, mask: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
    """``L_succ = -1/M sum_{tau+} 1/(T-1) sum_t f_t``."""
    pairs = (mask[:, 1:].sum(1)).clamp_min(1).to(scores.dtype)
    per_traj = scores.sum(-1) / pairs
    weight = success.to(scores.dtype)
    return -(per_traj * weight).sum(-1) / weight.sum().clamp_min(1)


def expected_infeasibility(scores: torch.Tensor, end_miss: torch.Tensor | None = None) -> torch.Tensor:
    """``E = -sum_t f_t`` per trajectory, ``(H, N)``: how infeasible the beliefs call it.
    With ``end_miss: (H, N)``, the belief that the last state is *not* in the final mode
    adds to it: a failure may also be one that never reaches the final mode."""
    expected = -scores.sum(-1)
    return expected if end_miss is None else expected + end_miss


def _mean_over_failures(per_traj: torch.Tensor, success: torch.Tensor) -> torch.Tensor:
    weight = (~success).to(per_traj.dtype)
    return (per_traj * weight).sum(-1) / weight.sum().clamp_min(1)


def failure_loss(scores: torch.Tensor, success: torch.Tensor, end_miss: torch.Tensor | None = None) -> torch.Tensor:
    """``L_fail = 1/N sum_{tau-} max(-1, sum_t f_t)``, i.e. ``max(-1, -E)`` with E of
    :func:`expected_infeasibility` (``end_miss`` included there)."""
    return _mean_over_failures((-expected_infeasibility(scores, end_miss)).clamp_min(-1.0), success)


def log_failure_loss(scores: torch.Tensor, success: torch.Tensor, end_miss: torch.Tensor | None = None) -> torch.Tensor:
    """L_fail in log space: ``1/N sum_{tau-} max(0, -log E)``, E as in :func:`failure_loss`,
    so ``E >= 1`` is the paper's clip.  Its gradient is the paper's scaled by ``1 / E``: a
    failure that the grounding calls feasible with saturated beliefs (E ~ 1e-10, where the
    paper's gradient vanishes) still pulls on the states that would explain it.  E sums
    products of beliefs, never differences, so float32 holds it without cancellation; it
    is clamped at 1e-30 (below that the failure passes no gradient, as in the paper)."""
    expected = expected_infeasibility(scores, end_miss)
    return _mean_over_failures((-expected.clamp_min(1e-30).log()).clamp_min(0.0), success)


def init_final_loss(log_beliefs: torch.Tensor, lengths: torch.Tensor, final: torch.Tensor | None = None) -> torch.Tensor:
    """``L_init + L_final``: cross-entropy of the first state against mode 0 and of the
    last valid state against mode K-1.  ``log_beliefs: (H, N, T, K)``, ``lengths: (N,)``;
    ``final: (N,) bool`` limits L_final to those trajectories (default: all)."""
    n = log_beliefs.shape[1]
    first = log_beliefs[:, :, 0, 0]
    last = log_beliefs[:, torch.arange(n, device=lengths.device), lengths - 1, -1]
    if final is None:
        return -(first.mean(-1) + last.mean(-1))
    weight = final.to(last.dtype)
    return -(first.mean(-1) + (last * weight).sum(-1) / weight.sum().clamp_min(1))


def dynamics_steps(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(n, t)``, ``(M,)`` each: the steps ``1 <= t <= T-2`` whose next step is valid, where
    L_dyn is evaluated (``mask: (N, T) bool``). psi runs on these alone, not on padding."""
    n, t = mask[:, 2:].nonzero(as_tuple=True)
    return n, t + 1


def dynamics_loss(beliefs: torch.Tensor, targets: torch.Tensor, predicted: torch.Tensor) -> torch.Tensor:
    """``L_dyn`` (Eq. 3): squared error of ``phi(s_t)^T psi(s_t - s_{t-1})`` against
    ``s_{t+1} - s_t``, averaged over the M steps of :func:`dynamics_steps`, ``(H,)``.

    ``beliefs: (H, M, K)`` at those steps; ``targets: (M, D)`` normalised ``s_{t+1} - s_t``;
    ``predicted: (H, M, K, D)``, each mode's prediction."""
    mixed = (beliefs[..., None] * predicted).sum(-2)
    error = ((mixed - targets) ** 2).mean(-1)
    return error.sum(-1) / max(error.shape[-1], 1)


def initial_mode_prior(logits: torch.Tensor) -> torch.Tensor:
    """Mean belief in any mode but the first, ``logits: (H, P, K)`` -> ``(H,)``.

    Not in the paper: a tie-breaker among groundings that explain the labels equally well.
    Evaluated on points spread over the state space, it leaves states that no label
    constrains in the initial mode instead of letting a later mode spill over them."""
    return (1.0 - torch.softmax(logits, dim=-1)[..., 0]).mean(-1)


OUTCOME_PRIOR = 0.01  # pseudo-successes (and pseudo-failures) per mode, see outcome_rates


def outcome_rates(beliefs: torch.Tensor, success: torch.Tensor, kinds: torch.Tensor) -> torch.Tensor:
    """``(H, G, K)``: each kind's success rate in each mode, the replays counted by their
    belief in that mode at the perturbation's onset. ``beliefs: (H, M, K)`` at the M
    onsets, ``success: (M,)`` float, ``kinds: (M, G)`` one-hot perturbation kinds.

    ``OUTCOME_PRIOR`` only keeps an empty mode's rate defined. A real prior (Beta(1, 1))
    rewards crowding same-outcome onsets into one mode, whose rate it biases least: on
    Lift, where every release fails, that alone merged "lift" into "hold"
    (history/manipulation-measurements.md)."""
    hits = torch.einsum("hmk,m,mg->hgk", beliefs, success, kinds)
    count = torch.einsum("hmk,mg->hgk", beliefs, kinds)
    return (hits + OUTCOME_PRIOR) / (count + 2 * OUTCOME_PRIOR)


def outcome_loss(beliefs: torch.Tensor, success: torch.Tensor, kinds: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of each perturbed replay's success label against the success rate of
    its kind in the mode where it began, ``p_i = sum_k b_ik r_{g_i k}`` (:func:`outcome_rates`),
    ``(H,)``; arguments as there.

    Not in the paper. A mode family is where the same perturbation has the same effect:
    letting go over the bin succeeds, letting go on the way there does not. L_succ and
    L_fail see only which transitions a replay makes, and a released object's fall can
    supply the transition in a few states of its own, so they leave where such a mode
    begins open; this loss places it where the perturbations' outcomes change. Where a
    kind's outcome is the same everywhere, it is zero whatever the modes."""
    rates = outcome_rates(beliefs, success, kinds)
    p = torch.einsum("hmk,mg,hgk->hm", beliefs, kinds, rates).clamp(1e-6, 1 - 1e-6)
    return -(success * p.log() + (1 - success) * (1 - p).log()).mean(-1)


def total_loss(log_beliefs: torch.Tensor, feasibility: torch.Tensor, mask: torch.Tensor, success: torch.Tensor,
               lengths: torch.Tensor, weights: LossWeights, dynamics: tuple | None = None,
               failures_keep_final: bool = True, log_failures: bool = False) -> dict[str, torch.Tensor]:
    """All terms and their weighted sum, each ``(H,)``.  ``log_beliefs: (H, N, T, K)``,
    log-softmax outputs of the classifier;
    ``dynamics``: ``((n, t), targets, predicted)``, the steps of :func:`dynamics_steps` and
    the rest of :func:`dynamics_loss`'s arguments, when lambda_d is used.

    ``failures_keep_final``: the paper's assumption that perturbations leave the final
    state in the final mode, so L_final covers every trajectory (true of 2D navigation).
    False where a failure can end elsewhere (a dropped cube): L_final then covers the
    successes only, and a failure may be explained by never reaching the final mode.
    ``log_failures``: L_fail in log space (:func:`log_failure_loss`) instead of the paper's."""
    scores = transition_scores(log_beliefs.exp(), feasibility, mask)
    end_miss = None
    if not failures_keep_final:
        end_miss = 1.0 - log_beliefs[:, torch.arange(len(lengths), device=lengths.device), lengths - 1, -1].exp()
    terms = {
        "succ": success_loss(scores, mask, success),
        "fail": (log_failure_loss if log_failures else failure_loss)(scores, success, end_miss),
        "init_final": init_final_loss(log_beliefs, lengths, None if failures_keep_final else success),
    }
    terms["total"] = (weights.success * terms["succ"] + weights.failure * terms["fail"]
                      + weights.init_final * terms["init_final"])
    if dynamics is not None:
        (n, t), targets, predicted = dynamics
        terms["dyn"] = dynamics_loss(log_beliefs[:, n, t].exp(), targets, predicted)
        terms["total"] = terms["total"] + weights.dynamics * terms["dyn"]
    return terms
