"""Policy-optimisation jobs on the actor-learner spine."""
from distirl.actors.runner import RLJobConfig, run_rl_job
from distirl.jobs import Job

JOBS = {"ppo": Job(config_cls=RLJobConfig, run=run_rl_job), "trpo": Job(config_cls=RLJobConfig, run=run_rl_job)}
