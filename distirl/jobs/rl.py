"""Policy-optimisation jobs on the actor-learner spine."""
from distirl.actors.resume import check_resume_checkpoint
from distirl.actors.runner import RL_SUMMARY_KEYS, RLJobConfig, run_rl_job
from distirl.jobs import Job

JOBS = {name: Job(config_cls=RLJobConfig, run=run_rl_job, workers="workers.num_workers",
                  check_resume=check_resume_checkpoint, summary_keys=RL_SUMMARY_KEYS)
        for name in ("ppo", "trpo", "reinforce", "sac", "td3", "pcl")}
