"""Experiments behind lanegraph bench and demo: the paper benchmark, the frame ablation, PostMerge tuning, synthetic statistics, speed runs, the demo."""
