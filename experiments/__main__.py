"""`python -m experiments NAME ...`: the one entry of every experiment (experiments/registry.py)."""
import sys

from experiments.registry import main

if __name__ == "__main__":
    sys.exit(main())
