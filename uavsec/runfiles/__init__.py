"""The run-files layer: run folder layout and discovery, the MCAP per-slot log (writer and reader), CSV/Parquet
export. Figures, claims and export stand on it; it loads no environment, learner or torch."""
