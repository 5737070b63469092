"""Studies built on the pipeline: the paper, Table 1, regression, sweeps, datasets,
measured data."""
