"""The summary keys each job reports, so the metrics a sweep may name (checked before any trial runs)."""
from __future__ import annotations

import fnmatch

# What each job reports: the numbers of its summary.json that a trial passes to Tune (run_trial), so the keys a
# sweep's ``metric`` may name. Jobs declare no such list of their own; this table follows the dicts their ``run``
# returns (distirl/jobs/*.py, the RL driver loop's ``_summary``) and RunFolder.write_summary's contract keys. A key
# may hold ``*`` (fnmatch) for the keys a job names after its config: a planner, a rejection reason. A job listed
# here reports a key in some configuration; a trial whose summary holds None there (a target it did not reach)
# counts as failed.
_ALWAYS = ("wall_s", "restarts", "dropped_messages")                   # numbers of runs.CONTRACT_KEYS in every job
_STEPS = ("env_steps", "env_steps_per_s")
_RL = (*_ALWAYS, *_STEPS, "eval_return", "best_eval_return", "best_eval_env_steps", "best_eval_policy_version",
       "train_wall_s", "learner_restarts", "dropped_stale", "nonfinite_updates", "policy_version", "updates",
       "credit_grants", "num_workers", "rejected_*", "refused_*")
_IMITATION = (*_RL, "expert_return", "random_return", "demo_trajectories", "demo_transitions", "expert_transitions",
              "normalized_score", "best_normalized_score", "steps_to_0.9", "wall_s_to_0.9", "expert_acc", "policy_acc",
              "kl", "beta", "disc_loss")
_BC = (*_ALWAYS, *_STEPS, "eval_return", "bc_loss", "bc_nll", "bc_action_error", "expert_return", "random_return",
       "fit_s", "normalized_score", "demo_trajectories")
_EASY21 = (*_ALWAYS, *_STEPS, "eval_return", "expected_return", "win_rate", "optimal_win_rate",
           "optimal_expected_return", "episodes", "dealer_stick")
_EASY21_LEARNER = (*_EASY21, "episodes_to_target", "target_win_rate", "policy_agreement", "train_s", "episodes_per_s")
_EASY21_DP = (*_EASY21, "iterations", "solve_s", "gap_to_optimum", "max_value_gap_to_reference", "gamma")
_IRL = (*_ALWAYS, "evd", "evd_relative", "reward_correlation", "optimal_value", "n_demos", "learn_s", "n_states",
        "n_features",
        # env.kind: mountaincar
        "true_return", "true_return_*", "eval_episodes", "expert_return", "model_s", "eval_s", "model_transitions")
_GCL = (*_ALWAYS, *_STEPS, "evd", "evd_relative", "evd_ratio", "reward_correlation", "optimal_value", "maxent_evd",
        "maxent_evd_ratio", "maxent_reward_correlation", "reward_correlation_with_maxent", "visitation_evd_ratio",
        "n_demos", "learn_s", "maxent_learn_s", "n_states", "n_features", "gcl_log_z", "gcl_ess",
        "gcl_discriminator_accuracy")
_MPC = (*_ALWAYS, *_STEPS, "eval_return", "eval_return_mean", "eval_return_std", "eval_terminated", "eval_env_steps",
        "planning_ms_per_step", "planning_ms_per_plan", "candidates_per_s", "evaluations_per_plan", "eval_wall_s",
        "train_wall_s", "model_one_step_mse", "error_horizon", "train_transitions", "decisions_before_eval",
        "planner_actors", "rollout_workers", "unexpected_episodes", "received_messages", "admitted_episodes",
        "refused_handshakes", "rejected_*", "cartpole_held_upright_episodes")
_SEARCH = (*_ALWAYS, *_STEPS, "problems", "blocks", "optimal_cost_median", "*_solved", "*_optimal", "*_cost_ratio",
           "*_expanded", "*_ms", "*_trials", "atomic_*_goals", "atomic_*_iw*_optimal")
REPORTED_KEYS: dict[str, tuple[str, ...]] = {
    **dict.fromkeys(("ppo", "trpo", "reinforce", "sac", "td3"), _RL),
    **dict.fromkeys(("gail", "vail", "airl", "dac", "gcl_continuous"), _IMITATION),
    "bc": _BC,
    **dict.fromkeys(("easy21_qlearning", "easy21_mc", "easy21_sarsa_lambda"), _EASY21_LEARNER),
    **dict.fromkeys(("easy21_policy_iteration", "easy21_value_iteration"), _EASY21_DP),
    **dict.fromkeys(("irl_linear", "irl_mmp", "irl_maxent", "irl_deep_maxent"), _IRL),
    "irl_app": (*_IRL, "iterations", "rl_steps", "t", "feature_match_error"),
    "gcl": _GCL,
    "mpc": _MPC,
    "search": _SEARCH,
}
"""Job name -> the summary keys (``*`` patterns allowed) whose numbers its trials report to Tune."""


def reports(job: str, key: str) -> bool | None:
    """Whether ``job`` reports the number ``key`` (a sweep metric); None for a job :data:`REPORTED_KEYS` lacks."""
    keys = REPORTED_KEYS.get(job)
    if keys is None:
        return None
    return any(fnmatch.fnmatchcase(key, k) if "*" in k else key == k for k in keys)
