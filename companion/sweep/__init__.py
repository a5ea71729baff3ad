"""Parameter sweeps: grid points over mission fields, each one `companion simulate` run,
executed on Dask distributed with results streamed to a CSV table."""
