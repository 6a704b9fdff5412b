"""The paper's experiments, one entry: `python -m experiments NAME` (experiments/registry.py)."""
