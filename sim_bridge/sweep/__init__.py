"""Parameter sweeps (`slungload sweep`): spec, run on Dask, report. Needs the `[sweep]` extra."""
