"""Benchmarks of the project: scripts run from the checkout's root as ``python -m bench.<name>`` (the list with
one line each is in ``bench/README.md``); their figures go to ``bench/figures/`` and BENCHMARKS.md."""
