"""Benchmarks, profilers and physics studies of the trainer and the envs: `python -m benchmarks.NAME`
(the Makefile's bench, bench-sharding, bench-rooms, profile and gpu-kernels targets call them). Speeds
are measured on a GPU and kept in results/bench/; none of this is needed to train."""
