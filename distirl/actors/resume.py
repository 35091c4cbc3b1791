"""``--resume`` of an RL job: its checkpoint read as plain data and checked against the run's config (the learner's
sections and counters, the algorithm, the reward learner, the networks it must fit) before anything is written.
``cfg`` here is an :class:`~distirl.actors.runner.RLJobConfig`."""
from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from distirl.config import ConfigError
from distirl.envs.make import spaces_of
from distirl.lifecycle import previous_path
from distirl.nets.checkpoint import CheckpointError, check_keys, load_checkpoint, restore_section
from distirl.rl.learner import Learner
from distirl.rl.offpolicy import OFF_POLICY, OffPolicyLearner
from distirl.rl.pcl_learner import PCLLearner


def read_checkpoint(ckpt: Path) -> tuple[bytes, dict[str, Any]]:
    """The bytes of ``ckpt`` for ``--resume`` and the tree they hold, checked to load as plain data; a ConfigError
    names the file and offers the previous checkpoint where one is kept."""
    prev = previous_path(ckpt)
    offer = f"; the previous checkpoint {prev} is kept: copy it over {ckpt.name} to resume from it" \
        if prev.is_file() else ""
    if not ckpt.is_file():
        raise ConfigError(f"--resume: no checkpoint at {ckpt}{offer}")
    data = ckpt.read_bytes()
    try:
        tree = load_checkpoint(data, str(ckpt))
    except ValueError as exc:
        raise ConfigError(f"--resume: {exc}{offer}") from None
    if not isinstance(tree, dict):
        raise ConfigError(f"--resume: {ckpt}: holds no learner state (the checkpoint is {type(tree).__name__}, "
                          f"expected a mapping of named states){offer}")
    return data, tree


def check_resume_checkpoint(cfg: Any, folder: Path, *,
                            reward_learner: Callable[[Any], Any] | None = None) -> None:
    """``--resume``'s check of ``folder/checkpoints/last.pt``, before anything of the run is written: it loads as
    plain data (:func:`read_checkpoint`); holds the sections, counters and types of the learner
    ``learner.algorithm`` picks, with a reward learner's state exactly when the job has one (``reward_learner``:
    ``cfg`` -> a fresh reward learner, for the imitation jobs); and its policy weights, optimiser or off-policy
    section and reward learner's state restore into throwaway copies of the networks this config builds (the env's
    spaces, ``policy.*``, the algorithm, the job's reward learner); its ``sampling`` section, where it has one, is
    well formed. A ConfigError names the file, the key and what is wrong, and the run's job, algorithm and env."""
    ckpt = Path(folder) / "checkpoints" / "last.pt"
    _, tree = read_checkpoint(ckpt)
    algorithm, source = cfg.learner.algorithm, str(ckpt)
    try:
        if algorithm in OFF_POLICY:
            OffPolicyLearner.check_state_tree(tree, source, algorithm=algorithm,
                                              reward_learner=reward_learner is not None)
        elif algorithm == "pcl":
            PCLLearner.check_state_tree(tree, source, reward_learner=reward_learner is not None)
        else:
            Learner.check_state_tree(tree, source, reward_learner=reward_learner is not None)
        _check_sampling_section(tree, source)
        _check_fits_networks(cfg, tree, source, reward_learner)
    except ValueError as exc:
        raise ConfigError(f"--resume: {exc} (this run: job '{cfg.job}', learner.algorithm '{algorithm}', env.id "
                          f"'{cfg.env.id}')") from None


def _check_sampling_section(tree: dict[str, Any], source: str) -> None:
    """The serial backend's ``sampling`` section (:mod:`distirl.actors.serial`), where the checkpoint has one."""
    import torch

    if "sampling" not in tree:
        return
    check_keys(tree["sampling"], {"exact": bool}, source, where="sampling.")
    if tree["sampling"]["exact"]:
        check_keys(tree["sampling"], {"samplers": list, "next": int, "restarts": int, "episode_returns": list,
                                      "admission": dict, "wire": dict, "torch_rng": torch.Tensor}, source,
                   where="sampling.")
    else:
        check_keys(tree["sampling"], {"reason": str}, source, where="sampling.")


def _check_fits_networks(cfg: Any, tree: dict[str, Any], source: str,
                         reward_learner: Callable[[Any], Any] | None) -> None:
    """Restore the checkpoint's policy weights, its optimiser (on-policy) or algorithm section (SAC, TD3) and its
    reward learner's state into throwaway networks built from ``cfg`` on the CPU (torch's global random state is
    left as it was); a CheckpointError names the key that does not fit. The optimiser's parameter groups and the
    presence of the minibatch RNG tell PPO, TRPO and REINFORCE apart."""
    import torch

    from distirl.nets.policy import ActorCritic
    from distirl.nets.squashed import DeterministicActor, SquashedGaussianActor
    from distirl.rl.ppo import PPO
    from distirl.rl.reinforce import REINFORCE
    from distirl.rl.sac import SAC
    from distirl.rl.td3 import TD3
    from distirl.rl.trpo import TRPO

    fits = functools.partial(restore_section, source)     # fits(key, restore, tree)
    algorithm = cfg.learner.algorithm
    obs_space, act_space = spaces_of(cfg.env)
    with torch.random.fork_rng(devices=[]):
        if reward_learner is not None:
            fresh = reward_learner(cfg)
            fits("reward_learner", fresh.load_state, tree)
        if algorithm in OFF_POLICY:
            actor = (DeterministicActor(obs_space, act_space, cfg.policy, cfg.td3.exploration_noise)
                     if algorithm == "td3" else SquashedGaussianActor(obs_space, act_space, cfg.policy))
            fits("weights", actor.set_weights, tree)
            absorbing = reward_learner is not None and bool(getattr(getattr(cfg, "adversarial", None), "absorbing",
                                                                    False))
            section = (TD3 if algorithm == "td3" else SAC)(actor, getattr(cfg, algorithm), cfg.policy,
                                                           absorbing=absorbing)
            fits(algorithm, section.load_state, tree)
            return
        policy = ActorCritic(obs_space, act_space, cfg.policy)
        fits("weights", policy.set_weights, tree)
        if algorithm == "pcl":
            from distirl.rl.path_replay import restored_replay
            from distirl.rl.pcl import PCL

            fits("pcl", PCL(policy, cfg.pcl).load_state, tree)
            if "replay" in tree:
                fits("replay", lambda state: restored_replay(state, cfg.pcl.replay_capacity, policy.obs_dim), tree)
            return
        algo = (TRPO(policy, cfg.trpo) if algorithm == "trpo" else REINFORCE(policy, cfg.reinforce)
                if algorithm == "reinforce" else PPO(policy, cfg.ppo))
        saved = tree["optimizer"].get("param_groups")
        if not isinstance(saved, list) or not all(isinstance(g, dict) and isinstance(g.get("params"), list)
                                                  for g in saved):
            raise CheckpointError(f"{source}: key 'optimizer.param_groups' must be a list of parameter groups")
        want = [(len(g["params"]), "betas" in g) for g in algo.optimizer.state_dict()["param_groups"]]
        got = [(len(g["params"]), "betas" in g) for g in saved]
        has_rng = getattr(algo, "rng", None) is not None
        if want != got or has_rng != ("algorithm_rng" in tree):
            raise CheckpointError(f"{source}: key 'optimizer' holds the optimiser of another algorithm than "
                                  f"learner.algorithm {algorithm} (parameter groups of {[n for n, _ in got]} tensors"
                                  f"{', a minibatch RNG' if 'algorithm_rng' in tree else ', no minibatch RNG'}; "
                                  f"{algorithm} has {[n for n, _ in want]}"
                                  f"{', a minibatch RNG' if has_rng else ', no minibatch RNG'})")
        fits("optimizer", algo.optimizer.load_state_dict, tree)
