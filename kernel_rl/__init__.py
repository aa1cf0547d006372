"""Kernel-based reinforcement learning for manipulation in clutter (Boularias, Bagnell & Stentz,
AAAI 2015, "Learning to Manipulate Unknown Objects in Clutter by Reinforcement"), on arrays.

    search = kernel_rl.loso_bandwidth_search(data)                      # §7
    decision = kernel_rl.decide(data, search.eps, key)                  # §5-6
    decision.action                                                     # candidate of s_t to execute

or, online, `KernelRLAgent` (choose / observe / save / load). Every stage is also usable alone:
`box_kernel` and `candidate_kernel` (§5), `nadaraya_watson` (eq. 1), `bellman_solve` and `policy_iteration` (§5),
`ucb_scores` / `ucb_choose` (§6), `loso_bellman_error` / `loso_bandwidth_search` (§7).
"""

from kernel_rl._src.agent import KernelRLAgent
from kernel_rl._src.bandwidth import (RULES, TARGETS, BandwidthSearch, loso_bandwidth_search,
                                      loso_bellman_error)
from kernel_rl._src.bellman import SOLVE_METHODS, bellman_solve
from kernel_rl._src.dataset import GRASP, PUSH, Dataset, episode_ids, make_dataset
from kernel_rl._src.decision import LEARNERS, Decision, decide
from kernel_rl._src.exploration import ucb_choose, ucb_scores
from kernel_rl._src.kernel import box_kernel, candidate_kernel
from kernel_rl._src.neighbours import Neighbours, neighbour_lists
from kernel_rl._src.policy_iteration import PolicyIterationResult, policy_iteration, policy_model
from kernel_rl._src.regression import discounted_returns, nadaraya_watson
from kernel_rl._src.sparse import KernelSums, kernel_sums

__all__ = [
    "BandwidthSearch",
    "Dataset",
    "Decision",
    "GRASP",
    "KernelRLAgent",
    "KernelSums",
    "LEARNERS",
    "Neighbours",
    "PUSH",
    "PolicyIterationResult",
    "RULES",
    "SOLVE_METHODS",
    "TARGETS",
    "bellman_solve",
    "box_kernel",
    "candidate_kernel",
    "decide",
    "discounted_returns",
    "episode_ids",
    "kernel_sums",
    "loso_bandwidth_search",
    "loso_bellman_error",
    "make_dataset",
    "nadaraya_watson",
    "neighbour_lists",
    "policy_iteration",
    "policy_model",
    "ucb_choose",
    "ucb_scores",
]
