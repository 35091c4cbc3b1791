#!/usr/bin/env python
"""Train or solve a distirl job: ``python launch.py --config configs/NAME.yaml [--workers N]``."""
import sys

from distirl.cli import main

if __name__ == "__main__":
    sys.exit(main())
