"""The stages of an experiment (paper Section IV): train, evaluate, bench, reproduce, the episode metrics, the
ablation and claims reports, plan CSVs and the nearest-user tour."""
