"""User tools that are not training jobs: ``python -m distirl.tools.mpc_reference``."""
